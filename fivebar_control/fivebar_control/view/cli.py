"""`fivebar view BAG --out run.html [--max-frames N]`: the replay page of a bag (:mod:`.page`)."""
from __future__ import annotations

import argparse
import sys


def cmd_view(args) -> int:
    from .page import decimation_note, write_view
    try:
        data = write_view(args.bag, args.out, args.max_frames)
    except (ValueError, LookupError, OSError) as exc:   # bad bag, missing file, unknown message type
        print(f"fivebar view: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {decimation_note(data)}")
    return 0


def add_command(subparsers) -> None:
    from .page import DEFAULT_MAX_FRAMES
    view = subparsers.add_parser("view", help="write a self-contained HTML replay page of a bag",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    view.add_argument("bag", help="cell bag (.mcap)")
    view.add_argument("--out", default="run.html", help="HTML file to write")
    view.add_argument("--max-frames", type=int, default=DEFAULT_MAX_FRAMES,
                      help="frames in the page at most (larger bags are decimated, and the page says by how much)")
    view.set_defaults(func=cmd_view)
