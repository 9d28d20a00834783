"""docs/foxglove/fivebar-cell.json: loaded as Foxglove's "Import from file" reads a layout, and every
topic and field it plots checked against the cell's contract (fivebar_msgs_py.layout and the ROS message
definitions), every user script's inputs and outputs against what the panels use.

Layout format (what Foxglove exports and imports): ``configById`` (panel id ``Type!name`` -> the panel's
config, the title in ``foxglovePanelTitle``; the ``title`` key is deprecated), ``layout`` (a mosaic tree of
panel ids: ``{first, second, direction: row|column, splitPercentage?}``), ``globalVariables``,
``userNodes`` (user scripts: ``name``, ``sourceCode``) and ``playbackConfig``. Plot series: ``value`` (a
message path), ``id``, ``label``, ``color``, ``enabled``, ``timestampMethod``, and for x-y plots
``xValuePath``, the series' own x values.
"""
import json
import re
from pathlib import Path

import pytest

from fivebar_control.bag.definitions import message_class
from fivebar_control.scenario import load_scenario
from fivebar_msgs_py import layout
from fivebar_sim.parameters import load_parameters

DOC = json.loads((Path(__file__).parents[1] / "docs" / "foxglove" / "fivebar-cell.json").read_text())
CONTRACT = {"/" + t.lstrip("/"): type_name for t, type_name in layout.MESSAGE_TYPES.items()}
ARRAY_FIELDS = {"/" + layout.COMMAND: layout.COMMAND_FIELDS, "/" + layout.DESIRED_MOTION: layout.DESIRED_FIELDS,
                "/" + layout.SUPERVISOR_STATUS: layout.SUPERVISOR_FIELDS}
NUMERIC = {"double", "float", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}
PANEL_TYPES = {"3D", "Plot", "RawMessages"}
#: What a series label says it plots -> the field of the contract it must read.
LABEL_FIELDS = {"commanded τ1": "tau_q11_Nm", "commanded τ2": "tau_q21_Nm", "σ": "sigma",
                "1/cond(A)": "inverse_condition", "desired": "y_m", "applied τ1": "q11", "applied τ2": "q21"}


def scripts() -> dict[str, dict]:
    """output topic -> {inputs, fields (of its Output type), source} of every user script."""
    out = {}
    for node in DOC["userNodes"].values():
        src = node["sourceCode"]
        output = re.search(r'export const output = "([^"]+)";', src).group(1)
        inputs = json.loads(re.search(r"export const inputs = (\[[^\]]*\]);", src).group(1))
        fields = re.search(r"type Output = \{([^}]*)\}", src).group(1)
        out[output] = {"inputs": inputs, "source": src,
                       "fields": {f.split(":")[0].strip() for f in fields.split(";") if f.strip()}}
    return out


def split_path(path: str) -> tuple[str, list[tuple[str, int | None]]]:
    """'/supervisor/status.data[1]' -> ('/supervisor/status', [('data', 1)])."""
    topic, _, rest = path.partition(".")
    parts = [re.fullmatch(r"(\w+)(?:\[(\d+)\])?", p) for p in rest.split(".")]
    assert all(parts), path
    return topic, [(m.group(1), None if m.group(2) is None else int(m.group(2))) for m in parts]


def check_path(path: str) -> tuple[str, str]:
    """Assert that ``path`` names a plottable number of the cell's contract or of a user script;
    returns (topic, the contract's name for the value: an array field, a joint or a script field)."""
    topic, parts = split_path(path)
    if topic in scripts():
        assert len(parts) == 1 and parts[0][1] is None and parts[0][0] in scripts()[topic]["fields"], path
        return topic, parts[0][0]
    assert topic in CONTRACT, f"{path}: {topic} is not a topic of the cell ({sorted(CONTRACT)})"
    cls = message_class(CONTRACT[topic])
    for i, (name, index) in enumerate(parts):
        types = cls.get_fields_and_field_types()
        assert name in types, f"{path}: {cls.__name__} has no field {name!r}"
        kind = types[name]
        if index is not None:
            element = re.fullmatch(r"sequence<(\w+)(?:, \d+)?>|(\w+)\[\d+\]", kind)
            assert element, f"{path}: {name} is not an array"
            kind = element.group(1) or element.group(2)
        if i < len(parts) - 1:
            cls = message_class(kind.replace("/", "/msg/") if "/msg/" not in kind else kind)
    assert kind in NUMERIC, f"{path}: {kind} is not a number"
    name, index = parts[-1]
    if topic in ARRAY_FIELDS:
        assert name == "data" and index < len(ARRAY_FIELDS[topic]), path
        return topic, ARRAY_FIELDS[topic][index]
    if CONTRACT[topic] == "sensor_msgs/msg/JointState" and index is not None:
        return topic, layout.JOINT_NAMES[index]
    return topic, name


def mosaic_leaves(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert set(node) <= {"first", "second", "direction", "splitPercentage"} and node["direction"] in ("row", "column")
    assert 0 < node.get("splitPercentage", 50) < 100
    return mosaic_leaves(node["first"]) + mosaic_leaves(node["second"])


def test_layout_has_foxgloves_structure_and_current_panel_titles():
    assert set(DOC) == {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    leaves = mosaic_leaves(DOC["layout"])
    assert sorted(leaves) == sorted(DOC["configById"]), "every panel shown once, none missing"
    for panel_id, config in DOC["configById"].items():
        assert panel_id.split("!")[0] in PANEL_TYPES and len(panel_id.split("!")) == 2, panel_id
        assert "title" not in config, f"{panel_id}: deprecated 'title' key"
        assert isinstance(config.get("foxglovePanelTitle"), str) and config["foxglovePanelTitle"], panel_id
    ids = [p["id"] for c in DOC["configById"].values() for p in c.get("paths", [])]
    assert len(ids) == len(set(ids)), "series ids are unique"
    for c in DOC["configById"].values():
        for p in c.get("paths", []):
            assert set(p) >= {"id", "value", "label", "color", "enabled", "timestampMethod"}, p
            assert p["timestampMethod"] in ("receiveTime", "headerStamp", "publishTime") and p["enabled"] is True
            assert re.fullmatch(r"#[0-9a-f]{6}", p["color"]), p


def test_every_plotted_path_exists_in_the_cells_contract():
    used = set()
    for panel_id, config in DOC["configById"].items():
        for p in config.get("paths", []):
            topic, field = check_path(p["value"])
            used.add(topic)
            if p["label"] in LABEL_FIELDS:
                assert field == LABEL_FIELDS[p["label"]], (panel_id, p)
            if config.get("xAxisVal") == "custom":
                # an x-y series: x and y of the same quantity, from the same messages (its own x values,
                # else the panel's)
                x_topic, x_field = check_path(p.get("xValuePath") or config["xAxisPath"]["value"])
                assert x_topic == topic and field.replace("y_", "x_") == x_field != field, (panel_id, p)
    assert {"/command", "/joint_states", "/supervisor/status", "/desired_motion"} <= used
    for output, script in scripts().items():
        assert output.startswith("/studio_script/") and output in used, output
        assert all(t in CONTRACT for t in script["inputs"]), script["inputs"]


def test_plots_show_what_issue_12_asks_for_with_the_cells_limits():
    by_label = {p["label"]: (pid, p["value"]) for pid, c in DOC["configById"].items() for p in c.get("paths", [])}
    torque_panel = by_label["commanded τ1"][0]
    assert {by_label[k][0] for k in ("commanded τ2", "applied τ1", "applied τ2", "+limit", "−limit")} == {torque_panel}
    assert by_label["ε"][0] == by_label["2ε"][0] == by_label["1/cond(A)"][0]
    assert check_path(by_label["|x − x_d|"][1])[1] == "error_m"
    assert check_path(by_label["σ"][1])[1] == "sigma"
    limits = scripts()["/studio_script/limits"]["source"]
    assert f"const TORQUE_LIMIT_NM = {max(load_parameters().torque_limit_Nm):g};" in limits
    assert f"const EPSILON = {load_scenario('paper').gains.epsilon:g};" in limits
    assert "tau_max_Nm: TORQUE_LIMIT_NM, tau_min_Nm: -TORQUE_LIMIT_NM" in limits and "2 * EPSILON" in limits
    tracking = scripts()["/studio_script/tracking"]["source"]
    nominal = load_parameters()
    assert f"const A = {nominal.actuated_joint_distance_m};" in tracking and f"const L = {nominal.link_length_m};" in tracking
    # joint order q11, q21, q12, q22, q13; desired x, y and the stamp at their DESIRED_FIELDS indices
    assert [layout.JOINT_NAMES.index(j) for j in ("q11", "q21", "q12", "q22", "q13")] == [0, 1, 2, 3, 4]
    assert "q[0] + q[2]" in tracking and "q[1] + q[3]" in tracking and "Math.sin(q[4])" in tracking
    assert (layout.DESIRED_FIELDS.index("x_m"), layout.DESIRED_FIELDS.index("y_m"),
            layout.DESIRED_FIELDS.index("stamp_ns")) == (0, 1, 11)
    assert "d[11]" in tracking and "d[0]" in tracking and "d[1]" in tracking
    assert "d[4], d[5]" in scripts()["/studio_script/accel_magnitude"]["source"]
    assert layout.DESIRED_FIELDS[4:6] == ("ax_mps2", "ay_mps2")


def test_3d_panel_draws_the_mechanism_topic_in_the_robots_frame():
    (panel,) = [c for pid, c in DOC["configById"].items() if pid.startswith("3D!")]
    assert panel["followTf"] == layout.WORLD_FRAME
    assert set(panel["topics"]) == {"/" + layout.MECHANISM} and panel["topics"]["/" + layout.MECHANISM]["visible"]
    assert CONTRACT["/" + layout.MECHANISM] == "visualization_msgs/msg/MarkerArray"
    grid = [g for g in panel["layers"].values() if g["layerId"] == "foxglove.Grid"]
    assert grid and all(g["frameId"] == layout.WORLD_FRAME for g in grid)


@pytest.mark.parametrize("path, problem", [("/joint_states.efort[0]", "no field"), ("/nowhere.data[0]", "not a topic"),
                                           ("/supervisor/status.layout", "not a number"),
                                           ("/studio_script/limits.nothing", "nothing")])
def test_the_path_check_catches_bad_paths(path, problem):
    with pytest.raises(AssertionError, match=problem):
        check_path(path)
