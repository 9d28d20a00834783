"""The numerical core and the offline bag tools (info, analyze, compare, recover) never load rclpy:
they run where ROS is not installed. Checked in a fresh interpreter, after really running each tool."""
import json
import pkgutil
import subprocess
import sys

from bag_synthetic import write_record_bag
from fivebar_control.headless import simulate
from fivebar_control.scenario import scenario_from_mapping

#: The ROS shells: nodes, the cell runner (it starts a graph), replay (it publishes), the live
#: Foxglove bridge (it subscribes).
ROS_SHELLS = ("fivebar_control.nodes", "fivebar_sim.plant_node", "fivebar_control.cell", "fivebar_control.bag.replay",
              "fivebar_control.view.foxglove")
SHORT = {"name": "short", "waypoints": [[0.0, 0.15], [0.0, 0.035]], "segment_duration_s": 0.3,
         "controller": "multi", "hold_s": 0.02}

CHECK = """
import json, sys
mods = json.loads(sys.argv[1])
for m in mods:
    __import__(m)
from fivebar_control.bag import cli
bag, other, out = sys.argv[2:5]
codes = [cli.main(["bag", "info", bag]), cli.main(["analyze", bag, "--out", out + "/a"]),
         cli.main(["compare", bag, other, "--out", out + "/c"]), cli.main(["bag", "recover", bag, out + "/r.mcap"])]
print(json.dumps({"codes": codes, "rclpy": sorted(m for m in sys.modules if m.split(".")[0] in ("rclpy", "rosidl_runtime_py"))}))
"""


def core_modules() -> list[str]:
    import fivebar_control
    import fivebar_sim
    names = [m.name for pkg in (fivebar_sim, fivebar_control)
             for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]
    return [n for n in names if not n.startswith(ROS_SHELLS)]


def test_core_and_offline_bag_tools_never_import_rclpy(tmp_path):
    sc = scenario_from_mapping(SHORT)
    rec, _ = simulate(sc)
    write_record_bag(tmp_path / "a.mcap", rec, sc)
    write_record_bag(tmp_path / "b.mcap", rec, sc.with_controller("ctc"), mode="realtime")
    mods = core_modules()
    assert "fivebar_control.bag.analyze" in mods and "fivebar_sim.kinematics" in mods
    got = subprocess.run([sys.executable, "-c", CHECK, json.dumps(mods), str(tmp_path / "a.mcap"),
                          str(tmp_path / "b.mcap"), str(tmp_path)], capture_output=True, text=True, timeout=240)
    assert got.returncode == 0, got.stderr
    result = json.loads(got.stdout.strip().splitlines()[-1])
    assert result == {"codes": [0, 0, 0, 0], "rclpy": []}, got.stderr



def test_output_into_a_closed_pipe_ends_quietly(tmp_path):
    """`fivebar bag info BAG | head`: the reader went away; exit 0, no traceback."""
    sc = scenario_from_mapping(SHORT)
    rec, _ = simulate(sc)
    write_record_bag(tmp_path / "a.mcap", rec, sc)
    code = "import sys; from fivebar_control.bag import cli; sys.exit(cli.main(sys.argv[1:]))"
    for args in (["bag", "info", str(tmp_path / "a.mcap")], ["analyze", str(tmp_path / "a.mcap"), "--out", str(tmp_path)]):
        proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        proc.stdout.close()                    # as `head` does once it has its lines
        err = proc.stderr.read().decode()
        assert proc.wait(timeout=120) == 0 and "Traceback" not in err and "BrokenPipe" not in err, err
