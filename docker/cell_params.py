"""Write the ROS 2 parameter file of the whole cell for one scenario and mode.

The Docker image runs this at build time for the built-in scenario in both modes; compose passes the
result to every `ros2 run ... --ros-args --params-file FILE -r __node:=NAME`. The parameters are the
ones `fivebar cell` and cell.launch.py give the nodes (fivebar_control.cell.node_parameters).

    python3 cell_params.py --scenario paper --mode lockstep --bag /bags/cell.mcap -o params.yaml
"""
import argparse
import sys
from pathlib import Path

from fivebar_control.cell import MODES, node_parameters, write_parameter_file
from fivebar_control.scenario import load_scenario


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper", help="'paper' (built in) or a scenario YAML file")
    parser.add_argument("--mode", default="lockstep", choices=MODES)
    parser.add_argument("--bag", default="/bags/cell.mcap", help="MCAP file the recorder writes")
    parser.add_argument("-o", "--output", required=True, help="parameter YAML to write")
    args = parser.parse_args(argv)
    params = node_parameters(load_scenario(args.scenario), args.mode, Path(args.bag), processes=True)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_parameter_file(params, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
