"""A study file: a base scenario, distributions over scenario keys, an optional random path, N runs.

Keys (docs/sweep.md): name, runs, seed (the study's; each run r draws from the generator seeded with
[seed, r]), base (``paper``, a scenario YAML path relative to the study file, or an inline scenario
mapping), set (fixed overrides of the base, by key path), sample ({key path: distribution}),
random_path (see :mod:`.paths`), report {maps: [[key, key], ...]}.

A key path names any scenario key, nested with dots: ``epsilon``, ``model_error.mass_scale``,
``gains.vc_kp``, ``plant.sensors.joint_position_noise_std_rad``. Distributions:
``{dist: uniform, low, high}``, ``{dist: normal, mean, std[, low, high]}`` (truncated by redrawing),
``{dist: choice, values[, weights]}``, ``{dist: grid, values}``. Grid keys form a Cartesian product
that the runs visit in turn (run r takes point r mod size; ``runs`` must be a multiple of the size).
Unless ``seed`` is sampled, each run gets its own sensor-noise seed from its generator.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ..multi import ControlGains
from ..scenario import BUILTIN
from .paths import RandomPathSpec, finite_number

STUDY_KEYS = {"name", "runs", "seed", "base", "set", "sample", "random_path", "report"}
DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "choice": ("values",),
                 "grid": ("values",)}
OPTIONAL = {"normal": ("low", "high"), "choice": ("weights",)}
#: Redraws allowed for a truncated normal before the study is refused.
TRUNCATION_TRIES = 1000


class StudyError(ValueError):
    """A study file that cannot be run; the message names the key."""


class InputsError(StudyError):
    """A run whose inputs cannot all be drawn; ``inputs`` holds those drawn before the failure."""

    def __init__(self, message: str, inputs: dict):
        super().__init__(message)
        self.inputs = inputs


def _number(value, key: str) -> float:
    if not finite_number(value):
        raise StudyError(f"{key}: expected a finite number, got {value!r}")
    return float(value)


def plain(value):
    """numpy scalars and tuples as plain Python values (what the scenario checks and JSON expect)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    return value


@dataclasses.dataclass(frozen=True)
class Distribution:
    """One sampled scenario key: ``sample(rng)`` draws a plain Python value."""

    key: str
    dist: str
    args: Mapping[str, Any]

    @classmethod
    def from_mapping(cls, key: str, spec: Any) -> "Distribution":
        where = f"sample.{key}"
        if not isinstance(spec, Mapping) or spec.get("dist") not in DISTRIBUTIONS:
            raise StudyError(f"{where}: expected {{dist: {' | '.join(DISTRIBUTIONS)}, ...}}, got {spec!r}")
        dist = spec["dist"]
        allowed = set(DISTRIBUTIONS[dist]) | set(OPTIONAL.get(dist, ())) | {"dist"}
        for name in spec:
            if name not in allowed:
                raise StudyError(f"{where}.{name}: not an argument of {dist} (arguments: {sorted(allowed - {'dist'})})")
        for name in DISTRIBUTIONS[dist]:
            if name not in spec:
                raise StudyError(f"{where}.{name}: missing (a {dist} needs {', '.join(DISTRIBUTIONS[dist])})")
        args = {k: v for k, v in spec.items() if k != "dist"}
        if dist in ("uniform", "normal"):
            for name in args:
                args[name] = _number(args[name], f"{where}.{name}")
        if dist == "uniform" and not args["low"] < args["high"]:
            raise StudyError(f"{where}: needs low < high, got [{args['low']}, {args['high']}]")
        if dist == "normal":
            if args["std"] <= 0.0:
                raise StudyError(f"{where}.std: must be > 0, got {args['std']}")
            if args.get("low", -math.inf) >= args.get("high", math.inf):
                raise StudyError(f"{where}: needs low < high")
        if dist in ("choice", "grid"):
            values = args["values"]
            if not isinstance(values, list) or not values:
                raise StudyError(f"{where}.values: expected a non-empty list, got {values!r}")
            if "weights" in args:
                w = args["weights"]
                if (not isinstance(w, list) or len(w) != len(values)
                        or any(_number(x, f"{where}.weights") < 0 for x in w) or sum(w) <= 0):
                    raise StudyError(f"{where}.weights: expected {len(values)} non-negative numbers, not all 0")
                args["weights"] = [float(x) / sum(w) for x in w]
        return cls(key, dist, args)

    def sample(self, rng: np.random.Generator):
        a = self.args
        if self.dist == "uniform":
            return float(rng.uniform(a["low"], a["high"]))
        if self.dist == "normal":
            low, high = a.get("low", -math.inf), a.get("high", math.inf)
            for _ in range(TRUNCATION_TRIES):
                value = float(rng.normal(a["mean"], a["std"]))
                if low <= value <= high:
                    return value
            raise StudyError(f"sample.{self.key}: no draw of normal({a['mean']}, {a['std']}) fell in "
                             f"[{low}, {high}] in {TRUNCATION_TRIES} tries")
        if self.dist == "choice":
            return plain(a["values"][int(rng.choice(len(a["values"]), p=a.get("weights")))])
        raise StudyError(f"sample.{self.key}: a grid is enumerated, not sampled")


def set_key(mapping: dict, key: str, value) -> None:
    """Set the scenario key path ``a.b.c`` in a nested mapping (creating the mappings on the way)."""
    parts = key.split(".")
    node = mapping
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        elif not isinstance(child, dict):
            raise StudyError(f"{key}: {'.'.join(parts[:i + 1])} is not a mapping in the base scenario")
        node = child
    node[parts[-1]] = copy.deepcopy(value)


@dataclasses.dataclass(frozen=True)
class Study:
    name: str
    runs: int
    seed: int
    base: Mapping[str, Any]          # the resolved base scenario mapping
    base_dir: str | None             # for a relative `parameters` path of the base
    fixed: Mapping[str, Any]         # key path -> value
    sampled: tuple[Distribution, ...]
    grid: tuple[Distribution, ...]
    random_path: RandomPathSpec | None
    maps: tuple[tuple[str, str], ...]
    source: Mapping[str, Any]        # the study mapping with `base` resolved (stored with the table)

    def __getstate__(self):
        """Pickled without the per-process caches (the workers build their own)."""
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_")}

    @property
    def fingerprint(self) -> str:
        """Hash of everything that decides a run's inputs (not ``runs``: a study can be extended)."""
        text = json.dumps({k: v for k, v in self.source.items() if k not in ("name", "runs", "report")}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def with_runs(self, runs: int) -> "Study":
        """The same study cut to (or extended to) ``runs`` runs: the same inputs run by run."""
        return study_from_mapping({**self.source, "runs": runs}, name=self.name)

    @property
    def grid_size(self) -> int:
        return math.prod(len(d.args["values"]) for d in self.grid)

    @property
    def input_keys(self) -> tuple[str, ...]:
        """Keys that vary from run to run (sampled, grid, the sensor seed, the random waypoints)."""
        keys = [d.key for d in self.grid] + [d.key for d in self.sampled]
        if "seed" not in keys:
            keys.append("seed")
        if self.random_path is not None:
            keys.append("waypoints")
        return tuple(keys)

    def inputs(self, run: int) -> dict[str, Any]:
        """The varying inputs of run ``run`` (a pure function of the study and the index)."""
        if not 0 <= run < self.runs:
            raise StudyError(f"run {run}: the study has runs 0..{self.runs - 1}")
        rng = np.random.default_rng([self.seed, run])
        out: dict[str, Any] = {}
        if self.grid:
            point = next(itertools.islice(itertools.product(*(d.args["values"] for d in self.grid)),
                                          run % self.grid_size, None))
            out.update({d.key: plain(v) for d, v in zip(self.grid, point)})
        try:
            for d in self.sampled:
                out[d.key] = d.sample(rng)
            if "seed" not in out:
                out["seed"] = int(rng.integers(2 ** 31))
            if self.random_path is not None:
                epsilon = out.get("epsilon", self.fixed.get("epsilon", self.base.get("epsilon", ControlGains().epsilon)))
                out["waypoints"] = self.random_path.generate(rng, self.base_scenario().plant_params, epsilon)
        except ValueError as exc:     # a truncated normal out of tries, a random path that cannot be drawn
            raise InputsError(str(exc), out) from None
        return out

    def complete(self, inputs: Mapping[str, Any]) -> bool:
        """Whether ``inputs`` hold every varying input (not the partial inputs of an InputsError)."""
        return set(self.input_keys) <= set(inputs)

    def scenario_mapping(self, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """The run's scenario: the base, the fixed overrides, then the run's inputs."""
        data = {**copy.deepcopy(dict(self.base)), "name": self.name}
        for key, value in {**self.fixed, **inputs}.items():
            set_key(data, key, value)
        if self.random_path is not None and not self.random_path.rest_outside_vc_band:
            data.setdefault("allow_rest_in_vc_band", True)
        return data

    def base_scenario(self):
        """The base scenario built once per process (its geometry is the random path's)."""
        from ..scenario import scenario_from_mapping
        cache = self.__dict__.get("_base_scenario")
        if cache is None:
            data = copy.deepcopy(dict(self.base))
            for key, value in self.fixed.items():
                set_key(data, key, value)
            cache = scenario_from_mapping(data, name=self.name, base_dir=self.base_path())
            object.__setattr__(self, "_base_scenario", cache)
        return cache

    def base_path(self) -> Path | None:
        return Path(self.base_dir) if self.base_dir else None

    def build(self, inputs: Mapping[str, Any]):
        """The run's Scenario (raises ScenarioError when the scenario is refused)."""
        from ..scenario import scenario_from_mapping
        return scenario_from_mapping(self.scenario_mapping(inputs), name=self.name, base_dir=self.base_path())


def _resolve_base(base, study_dir: Path | None) -> tuple[dict, str | None]:
    if isinstance(base, Mapping):
        return plain(base), str(study_dir) if study_dir else None
    if not isinstance(base, str):
        raise StudyError(f"base: expected {sorted(BUILTIN)}, a scenario YAML path or a scenario mapping, got {base!r}")
    if base in BUILTIN:
        text = (resources.files("fivebar_control") / "scenarios" / BUILTIN[base]).read_text()
        return yaml.safe_load(text), None
    path = Path(base)
    if not path.is_absolute() and study_dir is not None:
        path = study_dir / path
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise StudyError(f"base: cannot read scenario {str(path)!r}: {exc}") from None
    if not isinstance(data, Mapping):
        raise StudyError(f"base: {path} is not a scenario mapping")
    return data, str(path.parent)


def study_from_mapping(data: Mapping[str, Any], study_dir: Path | None = None, name: str = "study") -> Study:
    """Validate a study mapping; every error names the key. ``base`` paths are relative to ``study_dir``."""
    if not isinstance(data, Mapping):
        raise StudyError("study: expected a mapping at the top level")
    data = dict(data)
    stored_dir = data.pop("_base_dir", None)   # kept with a table's copy of the study
    unknown = set(data) - STUDY_KEYS
    if unknown:
        raise StudyError(f"{sorted(unknown)[0]}: unknown study key (known: {sorted(STUDY_KEYS)})")
    for key in ("base", "runs"):
        if key not in data:
            raise StudyError(f"{key}: missing (required study keys: base, runs)")
    runs, seed = data["runs"], data.get("seed", 0)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise StudyError(f"runs: expected a positive integer, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f"seed: expected a non-negative integer, got {seed!r}")
    base, base_dir = _resolve_base(data["base"], study_dir)
    base_dir = stored_dir or base_dir
    fixed = data.get("set") or {}
    sample = data.get("sample") or {}
    for key, value in (("set", fixed), ("sample", sample)):
        if not isinstance(value, Mapping):
            raise StudyError(f"{key}: expected a mapping of scenario key paths")
    both = set(fixed) & set(sample)
    if both:
        raise StudyError(f"set.{sorted(both)[0]}: also sampled; a key is either fixed or sampled")
    dists = [Distribution.from_mapping(str(k), v) for k, v in sample.items()]
    grid = tuple(d for d in dists if d.dist == "grid")
    sampled = tuple(sorted((d for d in dists if d.dist != "grid"), key=lambda d: d.key))
    random_path = None
    if data.get("random_path") is not None:
        if "waypoints" in sample or "waypoints" in fixed:
            raise StudyError("random_path: the waypoints are also set or sampled; use one of them")
        random_path = RandomPathSpec.from_mapping(data["random_path"])
    size = math.prod(len(d.args["values"]) for d in grid)
    if runs % size:
        raise StudyError(f"runs: {runs} is not a multiple of the grid size {size}")
    report = data.get("report") or {}
    if not isinstance(report, Mapping) or set(report) - {"maps"}:
        raise StudyError("report: expected {maps: [[key, key], ...]}")
    maps = []
    for i, pair in enumerate(report.get("maps") or []):
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(k, str) for k in pair)):
            raise StudyError(f"report.maps[{i}]: expected two key paths, got {pair!r}")
        maps.append((pair[0], pair[1]))
    name = str(data.get("name", name))
    source = {**plain(dict(data)), "name": name, "base": plain(base), "_base_dir": base_dir}
    study = Study(name=name, runs=runs, seed=seed, base=base, base_dir=base_dir,
                  fixed=plain(dict(fixed)), sampled=sampled, grid=grid, random_path=random_path,
                  maps=tuple(maps), source=source)
    for a, b in study.maps:
        for key in (a, b):
            if key not in study.input_keys:
                raise StudyError(f"report.maps: {key!r} is not a varying input (inputs: {list(study.input_keys)})")
    return study


def load_study(path: str | Path) -> Study:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise StudyError(f"study {str(path)!r}: cannot read it ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise StudyError(f"study {path}: not valid YAML: {exc}") from None
    return study_from_mapping(data, study_dir=path.parent.resolve(), name=path.stem)
