"""Type stubs of the pvfc package (see __init__.py for the documentation of every call)."""

import os
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str

_ScenarioLike = Union["Scenario", str, os.PathLike[str]]
_Vector = Union[Sequence[float], npt.NDArray[np.floating[Any]]]

class ScenarioError(ValueError):
    """A scenario, an override or an argument has an impossible value."""

    field: Optional[str]
    """The offending field as written in the scenario file (e.g. ``rhc.horizon``) or the
    argument, or None when no single field is to blame."""

class PvfcError(RuntimeError):
    """pvfc failed while working (a solver that did not converge, a frame that cannot be rendered)."""

def scenarios() -> List[str]:
    """The names of the embedded scenarios."""

class Scenario:
    """A simulation scenario; fields read and write as attributes, every write validated."""

    @classmethod
    def load(cls, name_or_path: Union[str, os.PathLike[str]]) -> Scenario:
        """An embedded scenario by name, or else a TOML file by path."""
    @classmethod
    def from_toml(cls, text: str, source_name: str = ...) -> Scenario:
        """Parses and validates TOML text."""
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        """Parses and validates the nested-dict form of ``to_dict``."""
    def to_toml(self) -> str:
        """The scenario as TOML text."""
    def to_dict(self) -> Dict[str, Any]:
        """The scenario as nested dicts with the TOML file's keys."""
    def replace(self, **values: Any) -> Scenario:
        """A copy with fields set by dotted path (``**{"rhc.horizon": 0.5}``), validated."""
    def save(self, path: Union[str, os.PathLike[str]]) -> Path:
        """Writes the scenario as a TOML file."""
    @property
    def name(self) -> str:
        """The scenario's name."""
    def __getattr__(self, name: str) -> Any: ...
    def __setattr__(self, name: str, value: Any) -> None: ...

class Run:
    """A finished closed-loop run."""

    @property
    def summary(self) -> Dict[str, Any]:
        """``summary.json`` as a dict."""
    @property
    def trajectory(self) -> Dict[str, npt.NDArray[np.float64]]:
        """The ``trajectory.csv`` columns by name."""
    @property
    def integral_cost(self) -> float:
        """J_I of eq. (33)."""
    @property
    def status(self) -> str:
        """``complete``, ``diverged`` or ``interrupted``."""
    @property
    def title(self) -> str:
        """``scenario / controller``."""
    def to_pandas(self) -> Any:
        """The trajectory as a pandas DataFrame (needs pandas)."""
    def save(
        self, directory: Union[str, os.PathLike[str]], overwrite: bool = ..., plots: bool = ...
    ) -> List[Path]:
        """Writes trajectory.csv, the plots and summary.json as ``pvfc simulate`` does."""

def simulate(
    scenario: _ScenarioLike,
    controller: str = ...,
    vision: Optional[str] = ...,
    duration: Optional[float] = ...,
    progress: Union[bool, Callable[[float], Any]] = ...,
) -> Run:
    """Runs a scenario in closed loop (``controller`` "rhc" or "passivity", ``vision``
    "points" or "pixels"); the GIL is released, Ctrl-C interrupts."""

class Solution:
    """The receding-horizon OCP solved once (``pvfc solve``)."""

    u: npt.NDArray[np.float64]
    """Optimal inputs, N × (n + 12)."""
    x: Dict[str, npt.NDArray[np.float64]]
    """Predicted states by component, N + 1 rows each."""
    scenario: str
    t: float
    horizon: float
    steps: int
    rho: float
    cost: float
    initial_guess_cost: float
    residual: float
    second_order: Dict[str, Any]
    initial_solve: Dict[str, Any]
    def to_dict(self) -> Dict[str, Any]:
        """The JSON of ``pvfc solve``."""

def solve(
    scenario: _ScenarioLike,
    at: float = ...,
    horizon: Optional[float] = ...,
    steps: Optional[int] = ...,
    rho: Optional[float] = ...,
    random_starts: Optional[int] = ...,
    seed: Optional[int] = ...,
    require_minimum: bool = ...,
) -> Solution:
    """Solves the OCP once at the visual loop's state at time ``at``."""

class Robot:
    """A serial-chain robot model (shipped name, DH ``.toml`` or ``.urdf``)."""

    def __init__(self, model: Union[str, os.PathLike[str]]) -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def dof(self) -> int: ...
    def mass_matrix(self, q: _Vector) -> npt.NDArray[np.float64]:
        """``M(q)``, n × n."""
    def gravity(self, q: _Vector) -> npt.NDArray[np.float64]:
        """``g(q)``."""
    def coriolis(self, q: _Vector, dq: _Vector) -> npt.NDArray[np.float64]:
        """``C(q, q̇) q̇``."""
    def coriolis_matrix(self, q: _Vector, dq: _Vector) -> npt.NDArray[np.float64]:
        """``C(q, q̇)``, n × n."""
    def hand_pose(self, q: _Vector) -> npt.NDArray[np.float64]:
        """``g_wh(q)``, 4 × 4."""
    def jacobian(self, q: _Vector) -> npt.NDArray[np.float64]:
        """Body Jacobian ``J_b(q)``, 6 × n."""
    @property
    def limits(self) -> List[Dict[str, Optional[float]]]:
        """Joint limits, base to tip."""
    def show(self, q: Optional[_Vector] = ..., dq: Optional[_Vector] = ...) -> Dict[str, Any]:
        """What ``pvfc robot show`` prints."""

def render(
    scenario: _ScenarioLike, pose: Optional[npt.ArrayLike] = ..., seed: Optional[int] = ...
) -> npt.NDArray[np.uint8]:
    """The camera's 8-bit frame of the target at ``pose`` (g_co, 4 × 4)."""

def detect(
    image: npt.NDArray[np.uint8], scenario: Optional[Union[Scenario, str]] = ...
) -> npt.NDArray[np.float64]:
    """Sub-pixel dot centroids (k × 2, pixels) of an H × W uint8 image."""

def track(
    frames: Union[Iterable[npt.NDArray[np.uint8]], str, os.PathLike[str]],
    scenario: _ScenarioLike = ...,
    frame_period: Optional[float] = ...,
    gain: Union[None, float, Sequence[float]] = ...,
    strict: bool = ...,
) -> Dict[str, Any]:
    """Detection, correspondence and the observer over a sequence of frames."""

class Sweep:
    out: Path
    runs: int
    files: List[Path]
    findings: List[str]
    @property
    def results_csv(self) -> Path: ...
    @property
    def summary(self) -> str: ...
    def rows(self) -> List[Dict[str, str]]: ...
    def to_pandas(self) -> Any: ...

def sweep(
    study: Union[str, "os.PathLike[str]"],
    executor: Optional[Any] = ...,
    out: Union[None, str, "os.PathLike[str]"] = ...,
    samples: Optional[int] = ...,
    batch_size: Optional[int] = ...,
    threads: Optional[int] = ...,
    progress: bool = ...,
) -> Sweep: ...
