"""`fivebar view BAG --out run.html [--max-frames N]`: the replay page of a bag (:mod:`.page`);
`fivebar foxglove [--host H] [--port P]`: the running cell served live to Foxglove (:mod:`.foxglove`)."""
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


def cmd_foxglove(args) -> int:
    import os
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    from .foxglove import main
    return main(["--ros-args", "-p", f"host:={args.host}", "-p", f"port:={args.port}"])


def add_command(subparsers) -> None:
    """The `view` and `foxglove` subcommands."""
    from .page import DEFAULT_MAX_FRAMES
    view = subparsers.add_parser("view", help="write a self-contained HTML replay page of a bag",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    view.add_argument("bag", help="cell bag (.mcap)")
    view.add_argument("--out", default="run.html", help="HTML file to write")
    view.add_argument("--max-frames", type=int, default=DEFAULT_MAX_FRAMES,
                      help="frames in the page at most (larger bags are decimated, and the page says by how much)")
    view.set_defaults(func=cmd_view)
    fox = subparsers.add_parser("foxglove", help="serve the running cell's topics to Foxglove (WebSocket)",
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    fox.add_argument("--host", default="127.0.0.1", help="address to bind (the cell's traffic stays on this machine)")
    fox.add_argument("--port", type=int, default=8765, help="TCP port (0: any free port)")
    fox.set_defaults(func=cmd_foxglove)
