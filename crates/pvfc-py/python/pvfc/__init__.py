"""pvfc: stabilizing predictive visual feedback control for fixed-camera robot systems.

A visual motion observer estimates a target's pose from four image points, and a
receding-horizon controller solved by C/GMRES (or the passivity-based law) drives a robot arm
(Murao, Kawai and Fujita 2011). This package is the Python front end of the Rust library the
``pvfc`` command line is built on: the same scenarios, the same runs, the same files.

>>> import pvfc
>>> s = pvfc.Scenario.load("paper-sim")
>>> s.rhc.horizon = 0.5                       # validated at once
>>> run = pvfc.simulate(s, controller="passivity", duration=0.5)
>>> run.summary["integral_cost"]              # J_I of eq. (33)
>>> run.trajectory["q1"]                      # numpy array, one value per servo step

Long calls (``simulate``, ``solve``, ``render``, ``track``, ``Run.save``) release the GIL, so
threads run simulations in parallel; Ctrl-C stops a running ``simulate`` (KeyboardInterrupt).
Bad input raises :class:`ScenarioError` (a ``ValueError``) naming the field; a failure while
working raises :class:`PvfcError` (a ``RuntimeError``).
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Union

import numpy as np

from . import _pvfc
from ._pvfc import PvfcError, ScenarioError, __version__

# `field` names what was wrong (as written in the scenario file, or the argument); None when
# no single field is to blame (a TOML syntax error, an unknown scenario).
ScenarioError.field = None

__all__ = [
    "PvfcError",
    "Robot",
    "Run",
    "Scenario",
    "ScenarioError",
    "Solution",
    "Sweep",
    "__version__",
    "detect",
    "render",
    "scenarios",
    "simulate",
    "solve",
    "sweep",
    "track",
]


def _scenario_error(field: Optional[str], message: str) -> ScenarioError:
    err = ScenarioError(message)
    err.field = field
    return err


def _jsonable(value: Any) -> Any:
    """numpy arrays and scalars as JSON-ready Python values (for scenario overrides)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, set)):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not a scenario value")


def _overrides_json(values: Mapping[str, Any]) -> str:
    """The JSON text of ``{dotted.path: value}``; a non-finite number is refused naming its field."""
    for path, value in values.items():
        if not isinstance(path, str):
            raise _scenario_error(None, f"a field path must be a string, got {path!r}")
        try:
            json.dumps(value, default=_jsonable, allow_nan=False)
        except ValueError:
            raise _scenario_error(
                path, f"invalid value for `{path}`: must be finite, got {value!r}"
            ) from None
        except TypeError as e:
            raise _scenario_error(path, f"invalid value for `{path}`: {e}") from None
    return json.dumps(dict(values), default=_jsonable, allow_nan=False)


class Scenario:
    """A simulation scenario: the TOML schema of ``pvfc scenario show``.

    Fields read as attributes (``s.duration``, ``s.rhc.horizon``, ``s.weights.q``); tables are
    sections that read and write the same way. Every assignment is validated at once, exactly
    as the command line validates a scenario (an impossible value raises
    :class:`ScenarioError` naming the field and leaves the scenario unchanged)::

        s = pvfc.Scenario.load("paper-sim")
        s.rhc.horizon = 0.5
        t = s.replace(**{"rhc.steps": 40, "weights.rho": 5.0})   # a changed copy

    A list field is replaced as a whole (``s.initial.q = [0.1, -0.2]``): changing one element
    of the list that was read changes only that copy.
    """

    __slots__ = ("_inner",)

    def __init__(self, inner: "_pvfc.Scenario") -> None:
        if not isinstance(inner, _pvfc.Scenario):
            raise TypeError("use Scenario.load, Scenario.from_toml or Scenario.from_dict")
        object.__setattr__(self, "_inner", inner)

    @classmethod
    def load(cls, name_or_path: Union[str, "os.PathLike[str]"]) -> "Scenario":
        """An embedded scenario by name (see :func:`scenarios`), or else a TOML file by path."""
        return cls(_pvfc.Scenario.load(os.fspath(name_or_path)))

    @classmethod
    def from_toml(cls, text: str, source_name: str = "<string>") -> "Scenario":
        """Parses and validates TOML text (parsing is strict: unknown keys are errors)."""
        return cls(_pvfc.Scenario.from_toml(text, source_name))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Scenario":
        """Parses and validates the nested-dict form of :meth:`to_dict`."""
        try:
            text = json.dumps(data, default=_jsonable, allow_nan=False)
        except (TypeError, ValueError) as e:
            raise _scenario_error(None, f"not a scenario: {e}") from None
        return cls(_pvfc.Scenario.from_json(text, "<dict>"))

    def to_toml(self) -> str:
        """The scenario as TOML text (what ``--scenario FILE`` reads)."""
        return self._inner.to_toml()

    def to_dict(self) -> Dict[str, Any]:
        """The scenario as nested dicts with the TOML file's keys (a fresh copy)."""
        return json.loads(self._inner.to_json())

    def replace(self, **values: Any) -> "Scenario":
        """A copy with fields set by dotted path, validated together as a file is::

            s.replace(duration=1.0, **{"rhc.horizon": 0.5, "timing.control_period": 0.002})

        Raises :class:`ScenarioError` naming the field for an unknown field, a value of the
        wrong type or an impossible value.
        """
        return Scenario(self._inner.with_values(_overrides_json(values)))

    def save(self, path: Union[str, "os.PathLike[str]"]) -> Path:
        """Writes the scenario as a TOML file (for ``pvfc simulate --scenario FILE``)."""
        p = Path(path)
        p.write_text(self.to_toml(), encoding="utf-8")
        return p

    @property
    def name(self) -> str:
        """The scenario's ``name``."""
        return self._inner.name

    def _set(self, values: Mapping[str, Any]) -> None:
        object.__setattr__(self, "_inner", self._inner.with_values(_overrides_json(values)))

    def _get(self, path: str) -> Any:
        node: Any = self.to_dict()
        for i, key in enumerate(path.split(".")):
            if not isinstance(node, dict) or key not in node:
                where = path.rsplit(".", 1)[0] if i else "the scenario"
                raise AttributeError(
                    f"{where} has no field `{key}` (or it is unset; set it with "
                    f"replace(**{{'{path}': ...}}))"
                )
            node = node[key]
        return _Section(self, path) if isinstance(node, dict) else node

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return self._get(name)

    def __setattr__(self, name: str, value: Any) -> None:
        self._set({name: value})

    def __dir__(self) -> List[str]:
        return sorted(set(super().__dir__()) | set(self.to_dict()))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Scenario) and self._inner == other._inner

    def __reduce__(self) -> Any:
        # Pickled as its TOML text (for multiprocessing): the round trip is exact.
        return (Scenario.from_toml, (self.to_toml(), self.name))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"pvfc.Scenario({self.name!r}, duration={self.duration})"


class _Section:
    """A table of a scenario (``s.rhc``): reads and validated writes of its fields."""

    __slots__ = ("_scenario", "_path")

    def __init__(self, scenario: Scenario, path: str) -> None:
        object.__setattr__(self, "_scenario", scenario)
        object.__setattr__(self, "_path", path)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return self._scenario._get(f"{self._path}.{name}")

    def __setattr__(self, name: str, value: Any) -> None:
        self._scenario._set({f"{self._path}.{name}": value})

    def __getitem__(self, name: str) -> Any:
        return self._scenario._get(f"{self._path}.{name}")

    def __setitem__(self, name: str, value: Any) -> None:
        self._scenario._set({f"{self._path}.{name}": value})

    def to_dict(self) -> Dict[str, Any]:
        """The table as a dict (a fresh copy)."""
        node: Any = self._scenario.to_dict()
        for key in self._path.split("."):
            node = node[key]
        return node

    def __dir__(self) -> List[str]:
        return sorted(self.to_dict())

    def __repr__(self) -> str:
        return f"<pvfc scenario section {self._path}: {self.to_dict()!r}>"


def _as_scenario(scenario: Union[Scenario, str, "os.PathLike[str]"]) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        return Scenario.load(scenario)
    raise TypeError(f"expected a pvfc.Scenario, a scenario name or a path, got {type(scenario).__name__}")


def scenarios() -> List[str]:
    """The names of the embedded scenarios (paper-sim, paper-sim-limits, paper-experiment, …)."""
    return list(_pvfc.scenarios())


class Run:
    """A finished closed-loop run (complete, diverged or interrupted: see ``summary["status"]``).

    ``summary`` is ``summary.json`` as a dict (the same keys and values), ``trajectory`` the
    columns of ``trajectory.csv`` as numpy arrays (one value per servo step; ``update_us`` is
    the solver's wall time, the only column that depends on the machine).
    """

    __slots__ = ("_inner", "_summary", "_trajectory")

    def __init__(self, inner: "_pvfc.Run") -> None:
        self._inner = inner
        self._summary: Optional[Dict[str, Any]] = None
        self._trajectory: Optional[Dict[str, np.ndarray]] = None

    @property
    def summary(self) -> Dict[str, Any]:
        """``summary.json`` as a dict."""
        if self._summary is None:
            self._summary = json.loads(self._inner.summary_json())
        return self._summary

    @property
    def trajectory(self) -> Dict[str, np.ndarray]:
        """The ``trajectory.csv`` columns by name (``t``, ``q1``…, ``er_px``…, ``update_us``)."""
        if self._trajectory is None:
            names, data = self._inner.trajectory()
            data.flags.writeable = False
            self._trajectory = {name: data[i] for i, name in enumerate(names)}
        return self._trajectory

    @property
    def integral_cost(self) -> float:
        """J_I of eq. (33) up to the last record (``summary["integral_cost"]``)."""
        return self.summary["integral_cost"]

    @property
    def status(self) -> str:
        """``complete``, ``diverged`` or ``interrupted``."""
        return self.summary["status"]

    @property
    def title(self) -> str:
        """``scenario / controller``, the plots' title."""
        return self._inner.title

    def to_pandas(self) -> "Any":
        """The trajectory as a pandas DataFrame (needs pandas: ``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Run.to_pandas needs pandas: pip install pandas") from None
        return pd.DataFrame({name: col for name, col in self.trajectory.items()})

    def save(
        self, directory: Union[str, "os.PathLike[str]"], overwrite: bool = False, plots: bool = True
    ) -> List[Path]:
        """Writes the files ``pvfc simulate`` writes (``trajectory.csv``, the plots and
        ``summary.json``, last) into ``directory``. A folder that holds a previous run is
        refused (:class:`ScenarioError` naming ``out``) unless ``overwrite``. Returns the paths.
        """
        return [Path(p) for p in self._inner.save(os.fspath(directory), overwrite, plots)]

    def __repr__(self) -> str:
        s = self.summary
        return (
            f"<pvfc.Run {self.title}: {s['status']}, J_I = {s['integral_cost']:.6g}, "
            f"{len(self.trajectory['t'])} records>"
        )


def _progress_printer(label: str) -> Callable[[float], None]:
    last = [-1]

    def show(fraction: float) -> None:
        percent = int(fraction * 100)
        if percent != last[0]:
            last[0] = percent
            sys.stderr.write(f"\r{label}: {percent:3d}%")
            if percent >= 100:
                sys.stderr.write("\n")
            sys.stderr.flush()

    return show


def simulate(
    scenario: Union[Scenario, str, "os.PathLike[str]"],
    controller: str = "rhc",
    vision: Optional[str] = None,
    duration: Optional[float] = None,
    progress: Union[bool, Callable[[float], Any]] = False,
) -> Run:
    """Runs a scenario in closed loop, as ``pvfc simulate`` does.

    ``controller`` is ``"rhc"`` (receding horizon control by C/GMRES) or ``"passivity"`` (the
    passivity-based law (20)); ``vision`` overrides the scenario's (``"points"`` or
    ``"pixels"``), ``duration`` its duration (s). ``progress=True`` prints the progress to
    stderr; a callable receives the fraction done (0–1) every 0.5 % of the run.

    The GIL is released while the run goes, so threads run simulations in parallel. Ctrl-C
    (KeyboardInterrupt) stops it within 0.5 % of the run. A run that diverges is returned with
    ``summary["status"] == "diverged"``; bad settings raise :class:`ScenarioError`.
    """
    s = _as_scenario(scenario)
    if progress is True:
        callback: Optional[Callable[[float], Any]] = _progress_printer(f"{s.name} / {controller}")
    elif progress is False or progress is None:
        callback = None
    elif callable(progress):
        callback = progress
    else:
        raise TypeError("progress must be a bool or a callable taking the fraction done")
    return Run(_pvfc.simulate(s._inner, controller, vision, duration, callback))


class Solution:
    """The receding-horizon OCP solved once (what ``pvfc solve`` prints).

    ``u`` is the (N × (n + 12)) optimal input ``[u_ξ; u_c; u_e]`` per stage, ``x`` the
    predicted states as a dict of arrays with N + 1 rows (``q``, ``xi``, ``p_ec``,
    ``rotvec_ec``, ``p_ee``, ``rotvec_ee``); ``cost`` is ``J_d``, ``residual`` ‖F‖,
    ``second_order`` the Hessian certificate. :meth:`to_dict` is the JSON of ``pvfc solve``.
    """

    __slots__ = ("_data", "u", "x")

    def __init__(self, data: Dict[str, Any]) -> None:
        self._data = data
        self.u: np.ndarray = np.asarray(data["u"], dtype=float)
        nodes = data["x"]
        keys = nodes[0].keys() if nodes else []
        self.x: Dict[str, np.ndarray] = {
            k: np.asarray([node[k] for node in nodes], dtype=float) for k in keys
        }

    def to_dict(self) -> Dict[str, Any]:
        """The solution as ``pvfc solve`` prints it (a fresh copy)."""
        return json.loads(json.dumps(self._data))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._data[name]
        except KeyError:
            raise AttributeError(f"a Solution has no `{name}`") from None

    def __dir__(self) -> List[str]:
        return sorted(set(super().__dir__()) | set(self._data))

    def __repr__(self) -> str:
        d = self._data
        return (
            f"<pvfc.Solution {d['scenario']} at t = {d['t']} s: T = {d['horizon']}, N = {d['steps']}, "
            f"J_d = {d['cost']:.6g}, ‖F‖ = {d['residual']:.2e}, "
            f"minimum = {d['second_order']['is_minimum']}>"
        )


def solve(
    scenario: Union[Scenario, str, "os.PathLike[str]"],
    at: float = 0.0,
    horizon: Optional[float] = None,
    steps: Optional[int] = None,
    rho: Optional[float] = None,
    random_starts: Optional[int] = None,
    seed: Optional[int] = None,
    require_minimum: bool = False,
) -> Solution:
    """Solves the receding-horizon OCP once at the visual loop's state at time ``at`` (of a
    passivity-law run; 0 is the initial state), as ``pvfc solve`` does: multi-start, horizon
    continuation, trust region to ‖F‖ < 1e-10 and the smallest Hessian eigenvalue. ``horizon``,
    ``steps``, ``rho``, ``random_starts`` and ``seed`` override the scenario's;
    ``require_minimum`` makes an uncertified result an error. The GIL is released meanwhile.
    """
    s = _as_scenario(scenario)
    text = _pvfc.solve(s._inner, at, horizon, steps, rho, random_starts, seed, require_minimum)
    return Solution(json.loads(text))


def _joints(values: Any, field: str) -> np.ndarray:
    a = np.ascontiguousarray(values, dtype=np.float64)
    if a.ndim != 1:
        raise _scenario_error(field, f"invalid value for `{field}`: must be a vector, got shape {a.shape}")
    return a


class Robot:
    """A serial-chain robot model: ``Robot("puma560")``, ``"ur5"``, ``"panda"``, ``"planar2"``,
    ``"elbow3"``, a DH table (``.toml``) or a URDF file (``.urdf``), as a scenario's
    ``arm.source`` takes them. Joint vectors are any 1-D array-likes of ``dof`` numbers;
    results are numpy arrays. The dynamics are ``M(q) q̈ + C(q, q̇) q̇ + g(q) = τ``.
    """

    __slots__ = ("_inner",)

    def __init__(self, model: Union[str, "os.PathLike[str]"]) -> None:
        self._inner = _pvfc.Robot(os.fspath(model))

    @property
    def name(self) -> str:
        """The model as named."""
        return self._inner.name

    @property
    def dof(self) -> int:
        """Joints n."""
        return self._inner.dof

    def mass_matrix(self, q: Any) -> np.ndarray:
        """``M(q)``, n × n, symmetric positive definite."""
        return self._inner.mass_matrix(_joints(q, "q"))

    def gravity(self, q: Any) -> np.ndarray:
        """``g(q)``: the gravity torque (n)."""
        return self._inner.gravity(_joints(q, "q"))

    def coriolis(self, q: Any, dq: Any) -> np.ndarray:
        """``C(q, q̇) q̇``: the Coriolis and centrifugal torque (n)."""
        return self._inner.coriolis(_joints(q, "q"), _joints(dq, "dq"))

    def coriolis_matrix(self, q: Any, dq: Any) -> np.ndarray:
        """``C(q, q̇)`` in Christoffel form (``Ṁ − 2C`` is skew-symmetric), n × n."""
        return self._inner.coriolis_matrix(_joints(q, "q"), _joints(dq, "dq"))

    def hand_pose(self, q: Any) -> np.ndarray:
        """``g_wh(q)``: the hand's pose in the world as a 4 × 4 homogeneous transform."""
        return self._inner.hand_pose(_joints(q, "q"))

    def jacobian(self, q: Any) -> np.ndarray:
        """The body Jacobian ``J_b(q)``, 6 × n: ``V^b_wh = J_b q̇`` with ``[v; ω]`` in the hand frame."""
        return self._inner.jacobian(_joints(q, "q"))

    @property
    def limits(self) -> List[Dict[str, Optional[float]]]:
        """Joint limits, base to tip: ``lower``, ``upper`` (rad or m), ``velocity``, ``effort``
        (None where the model has none)."""
        return json.loads(self._inner.limits_json())

    def show(self, q: Any = None, dq: Any = None) -> Dict[str, Any]:
        """What ``pvfc robot show MODEL --q … --dq …`` prints (zeros by default), as a dict."""
        n = self.dof
        q = np.zeros(n) if q is None else q
        dq = np.zeros(n) if dq is None else dq
        return json.loads(self._inner.show_json(_joints(q, "q"), _joints(dq, "dq")))

    def __repr__(self) -> str:
        return f"pvfc.Robot({self.name!r}, dof={self.dof})"


def _image(image: Any, field: str) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise _scenario_error(field, f"invalid value for `{field}`: must be a uint8 image, got dtype {a.dtype}")
    if a.ndim != 2:
        raise _scenario_error(field, f"invalid value for `{field}`: must be an H × W grey image, got shape {a.shape}")
    return np.ascontiguousarray(a)


def render(
    scenario: Union[Scenario, str, "os.PathLike[str]"],
    pose: Any = None,
    seed: Optional[int] = None,
) -> np.ndarray:
    """The 8-bit frame the scenario's camera takes of its target (an H × W uint8 array): a light
    plate with four dark anti-aliased dots, drawn with the scenario's ``[pixels]`` settings
    (blur, sensor noise seeded by ``seed``, default the scenario's ``seed``). ``pose`` is
    ``g_co`` (camera ← object) as a 4 × 4 homogeneous transform; default: the start.
    """
    s = _as_scenario(scenario)
    p = None if pose is None else np.ascontiguousarray(pose, dtype=np.float64)
    return _pvfc.render(s._inner, p, seed)


def detect(image: Any, scenario: Optional[Union[Scenario, str]] = None) -> np.ndarray:
    """The dots in an H × W uint8 image: a (k × 2) array of sub-pixel centroids ``(u, v)`` in
    pixels (pixel ``(i, j)`` has its centre at ``(i + ½, j + ½)``), in raster order. The
    scenario's ``[pixels]`` detector settings are used when one is given, else the defaults.
    """
    inner = None if scenario is None else _as_scenario(scenario)._inner
    centroids, _threshold = _pvfc.detect(_image(image, "image"), inner)
    return centroids


def track(
    frames: Union[Iterable[Any], str, "os.PathLike[str]"],
    scenario: Union[Scenario, str, "os.PathLike[str]"] = "paper-sim",
    frame_period: Optional[float] = None,
    gain: Union[None, float, Sequence[float]] = None,
    strict: bool = False,
) -> Dict[str, Any]:
    """Detection, correspondence and the visual motion observer (no arm) over a sequence of
    H × W uint8 frames, or the PNG files of a folder, as ``pvfc track`` does, with the
    scenario's camera, target and initial estimate.

    ``frame_period`` is the time between frames (default: the scenario's camera period),
    ``gain`` the observer gain K_e (one value or six; default: ``passivity.k_e``); with
    ``strict`` an unreadable frame is an error instead of a skipped row. Returns a dict with one
    entry per frame: ``frame`` (index or file name), ``status`` (``ok`` or ``skipped:<why>``),
    ``blobs``, and the estimate ḡ_co after it as ``position`` (k × 3, m) and
    ``rotation_vector`` (k × 3, rad), and ``estimation_error`` (k × 6, NaN where unused).
    """
    s = _as_scenario(scenario)
    if gain is not None:
        gain = [float(gain)] if np.isscalar(gain) else [float(g) for g in gain]  # type: ignore[union-attr]
    if isinstance(frames, (str, os.PathLike)):
        text = _pvfc.track(s._inner, None, os.fspath(frames), frame_period, gain, strict)
    else:
        images = [_image(f, f"frames[{i}]") for i, f in enumerate(frames)]
        text = _pvfc.track(s._inner, images, None, frame_period, gain, strict)
    rows = json.loads(text)
    nan6 = [math.nan] * 6
    return {
        "frame": [r["frame"] for r in rows],
        "status": [r["status"] for r in rows],
        "blobs": np.asarray([r["blobs"] for r in rows], dtype=np.int64),
        "position": np.asarray([r["position"] for r in rows], dtype=float).reshape(-1, 3),
        "rotation_vector": np.asarray([r["rotation_vector"] for r in rows], dtype=float).reshape(-1, 3),
        "estimation_error": np.asarray(
            [r["estimation_error"] or nan6 for r in rows], dtype=float
        ).reshape(-1, 6),
    }


# --- Studies: parameter sweeps and Monte Carlo runs (``pvfc sweep``) --------------------------


def _run_batch(resolved_study: str, indices: List[int]) -> List[str]:
    """Runs these runs of a resolved study in this process and returns their ``results.csv``
    lines. What :func:`sweep` submits to an executor: a module-level function, so that process
    pools and Dask pickle it by reference."""
    return list(_pvfc.study_run(resolved_study, [int(i) for i in indices]))


class Sweep:
    """The results of a study run by :func:`sweep`: the folder it wrote (``results.csv``,
    ``study.toml``, ``summary.md`` and the figures), the number of runs and the findings."""

    def __init__(self, out: Path, info: Mapping[str, Any]) -> None:
        self.out = out
        self.runs: int = int(info["runs"])
        self.files: List[Path] = [Path(f) for f in info["files"]]
        self.findings: List[str] = list(info["findings"])

    @property
    def results_csv(self) -> Path:
        """Path of ``results.csv`` (one row per run, in run order)."""
        return self.out / "results.csv"

    @property
    def summary(self) -> str:
        """The text of ``summary.md``."""
        return (self.out / "summary.md").read_text(encoding="utf-8")

    def rows(self) -> List[Dict[str, str]]:
        """``results.csv`` as a list of dicts (column → text; empty text for a figure the run
        did not reach)."""
        import csv

        with open(self.results_csv, newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))

    def to_pandas(self) -> Any:
        """``results.csv`` as a pandas DataFrame (pandas must be installed)."""
        import pandas as pd

        return pd.read_csv(self.results_csv)

    def __repr__(self) -> str:
        return f"Sweep({self.runs} runs in {str(self.out)!r})"


def _resolve_study(study: Union[str, "os.PathLike[str]"], samples: Optional[int]) -> "tuple[str, int, str]":
    if isinstance(study, str) and "\n" in study:
        return _pvfc.study_resolve("<study text>", study, samples)
    return _pvfc.study_resolve(os.fspath(study), None, samples)


def sweep(
    study: Union[str, "os.PathLike[str]"],
    executor: Optional[Any] = None,
    out: Union[None, str, "os.PathLike[str]"] = None,
    samples: Optional[int] = None,
    batch_size: Optional[int] = None,
    threads: Optional[int] = None,
    progress: bool = False,
) -> Sweep:
    """Runs a study, as ``pvfc sweep`` does, and writes its folder ``out`` (default
    ``out/<study name>``).

    ``study`` is a study file, an embedded study name (``"robustness"``) or the TOML text of
    one. Without ``executor`` the runs go to the library's own thread pool in this process
    (``threads``, default one per core). With any :class:`concurrent.futures.Executor` — a
    ``ProcessPoolExecutor``, or a Dask ``distributed.Client``'s ``client.get_executor()`` — the
    runs are submitted in batches of ``batch_size`` (default: about 64 batches in all), each
    batch a call of a module-level function with the self-contained resolved study, so a
    worker needs only ``pvfc`` installed. The rows come back in run order, and ``results.csv``
    is identical, byte for byte, to the one ``pvfc sweep`` writes. ``samples`` replaces the
    study's Monte Carlo samples. With ``progress`` a line per finished batch goes to stderr.
    """
    resolved, runs, name = _resolve_study(study, samples)
    folder = Path(out) if out is not None else Path("out") / name
    if executor is None:
        info = _pvfc.study_sweep_local(resolved, os.fspath(folder), threads)
        return Sweep(folder, json.loads(info))
    if batch_size is None:
        batch_size = max(1, math.ceil(runs / 64))
    if batch_size < 1:
        raise _scenario_error("batch_size", f"batch_size must be at least 1, got {batch_size}")
    batches = [list(range(i, min(i + batch_size, runs))) for i in range(0, runs, batch_size)]
    futures = [executor.submit(_run_batch, resolved, b) for b in batches]
    lines: List[str] = []
    try:
        for k, fut in enumerate(futures):
            lines.extend(fut.result())
            if progress:
                print(f"sweep {name}: {len(lines)}/{runs} runs", file=sys.stderr)
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    info = _pvfc.study_write(resolved, lines, os.fspath(folder))
    return Sweep(folder, json.loads(info))
