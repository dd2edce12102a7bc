"""The plant registry: every closed loop the tool can replay, behind one small interface.

To add a plant: a plant module under :mod:`mcs_replay.plants`, its loop under
:mod:`mcs_replay.sim`, and one :class:`PlantDef` in :data:`PLANTS`.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InputError, SelectorError, SpecError
from ..signals import SignalPair
from ..spec import FilterSpec, assign_labels, parse_filter_spec, parse_run_spec
from . import CompareMode, Noise, Run, SimBatch

__all__ = ["PLANTS", "PlantDef", "apply_kinematics", "get_plant"]


@dataclass(frozen=True)
class PlantDef:
    """A replayable closed loop."""

    name: str
    """Its name on the command line."""
    summary: str
    """One line."""
    rate_hz: float
    """The control rate the paper uses for it (the default tick rate of a replay)."""
    modes: tuple[str, ...]
    """Setpoint modes (the first is the default); ``("",)`` for a plant with one."""
    axes: Callable[[str], tuple[str, ...]]
    """``axes(mode) -> tuple of str``: the setpoint axes of a mode."""
    gain_docs: dict[str, str]
    """Gain name -> meaning and unit (what ``--run`` takes besides filter parameters)."""
    params_type: type
    """The parameter dataclass, with ``from_mapping(mapping, source=...)``."""
    simulate: Callable[..., SimBatch]
    """``simulate(setpoints, h0, runs, *, mode, setpoint_mode, params, noise, t_ns, signals=None) ->
    SimBatch``; ``signals``: the names the caller reads (the batch holds at least those; None: every
    signal)."""
    paper_runs: Callable[[], Sequence[Run]]
    """The paper's two runs (``conventional``, ``mcs``) for this plant."""
    paper_filter: Callable[[str], FilterSpec]
    """``paper_filter(name) -> FilterSpec``: the paper's setting of a generator for this plant."""
    response: Callable[[str], str]
    """``response(axis) -> str``: the SimBatch signal holding the controlled state of an axis."""
    reference: Callable[[str], str]
    """``reference(axis) -> str``: the signal holding the generator's q of an axis."""
    commands: tuple[str, ...]
    """The signals holding the controller's commands."""
    command: Callable[[str], str]
    """``command(axis) -> str``: the command signal that acts on an axis (for effort metrics)."""
    gains: Callable[[Run], dict[str, float]]
    """``gains(run) -> dict``: every gain a run uses (its own, the paper's where it gives none)."""
    command_limits: tuple[float, float] | None = None
    """The limits of the first command, if it has fixed ones."""
    signal_docs: dict[str, str] = field(default_factory=dict)
    """SimBatch signal name -> meaning and unit."""
    channels: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """``state``, ``reference``, ``command`` -> the SimBatch signals each output channel holds
    (``/mcs_replay/sim/<run>/<kind>``, JSON Schema ``schemas/sim_<plant>_<kind>.json``)."""
    default_params: Any = None
    """The parameters a job starts from before its parameter file (None: ``params_type()``). The quadrotor's
    take ``kinematics = "exact"`` (a replay of a flown log); ``reproduce`` calls the loops with the
    paper's ``QuadrotorParams()``."""
    params_note: Callable[[Path], str] | None = None
    """``params_note(path) -> str``: one line on a parameter file for the outputs of a replay that loads it
    (the twin's: its log and held-out figures); None: nothing to say."""
    default_gains: str = "paper's"
    """Where a run's gains come from when it gives none, for tables: the paper's, or (the twin) the log's
    controller and the run's default ``kff``."""
    log_frame: bool = False
    """The plant lives in the log's own frame (the rate twin, identified in it): no frame conversion, and
    ``--frame`` is refused."""
    rate_param: str | None = None
    """The field of the plant's parameters that holds the controller's rate, Hz (the twin's ``control_rate``,
    the rate it was fitted at): the default tick rate of a replay instead of :attr:`rate_hz`. None: the
    parameters hold none."""
    px4_flight: bool = False
    """Its logs are PX4 flights: a replay with no ``-s`` takes the rate loop's streams from their PX4 names
    and, with no ``--start/--end``, replays the flight (first take-off to last landing)."""

    def rate_for(self, params: Any) -> tuple[float, str]:
        """The default tick rate with these parameters, Hz, and why.

        Parameters
        ----------
        params : object
            The plant's parameters (:func:`load_plant_params`).
        """
        if self.rate_param is not None and getattr(params, self.rate_param, None):
            return float(getattr(params, self.rate_param)), f"the twin's {self.rate_param}"
        return self.rate_hz, f"the {self.name}'s control rate"

    def resolve_mode(self, mode: str | None) -> tuple[str, tuple[str, ...]]:
        """The setpoint mode (``None``: the default) and its axes.

        Parameters
        ----------
        mode : str or None
            The ``--mode`` given.

        Raises
        ------
        SpecError
            If the plant has no such mode; the message lists its modes.
        """
        mode = mode or self.modes[0]
        if mode not in self.modes:
            raise SpecError(f"the {self.name} has no setpoint mode {mode!r} "
                            f"(modes: {', '.join(m for m in self.modes if m) or 'none'})", where="--mode")
        return mode, self.axes(mode)

    def frame_axes(self, mode: str | None) -> tuple[str, ...]:
        """The axes :func:`~mcs_replay.frames.resolve_frame` should see for a mode: none for a plant in the
        log's own frame (:attr:`log_frame`), which converts nothing and takes no ``--frame``.

        Parameters
        ----------
        mode : str or None
            The setpoint mode (None: the default).
        """
        return () if self.log_frame else self.resolve_mode(mode)[1]

    def name_setpoints(self, pairs: Sequence[SignalPair], mode: str) -> dict[str, SignalPair]:
        """Assign each setpoint (and its measured state) to the plant axis it commands.

        A plant with one axis takes exactly one setpoint, whatever its name; otherwise
        each setpoint's name must be one of the mode's axes.

        Parameters
        ----------
        pairs : sequence of SignalPair
            The setpoints as read.
        mode : str
            The setpoint mode.

        Raises
        ------
        SelectorError
            If a setpoint is not an axis of the mode, or a one-axis plant gets several.
        """
        axes = self.axes(mode)
        if len(axes) == 1:
            if len(pairs) != 1:
                raise SelectorError(f"the {self.name} takes one setpoint ({axes[0]}), got {len(pairs)}",
                                    where="-s/--setpoint")
            return {axes[0]: pairs[0]}
        named = {}
        for p in pairs:
            if p.name not in axes:
                raise SelectorError(
                    f"setpoint {p.name!r} is not an axis the {self.name} takes in {mode} mode "
                    f"({', '.join(axes)}); name it with AXIS=SELECTOR", where="-s/--setpoint")
            named[p.name] = p
        return named

    def load_params(self, mapping: Mapping[str, Any] | None, source: str | None = None) -> Any:
        """The plant's parameters: defaults with ``mapping``'s values replaced.

        Parameters
        ----------
        mapping : Mapping or None
            Parameter name -> value (a TOML file's table).
        source : str, optional
            Where the mapping came from, for messages.

        Returns
        -------
        object
            A ``params_type``: :attr:`default_params` (or the type's defaults) with
            ``mapping``'s values replaced.
        """
        return self.params_type.from_mapping(mapping or {}, base=self.default_params, source=source)


def _helicopter() -> PlantDef:
    from ..controllers import pid
    from ..plants.helicopter import HelicopterParams
    from . import helicopter_loop as loop

    def simulate(setpoints: Mapping[str, np.ndarray], h0: float, runs: Sequence[Run], *,
                 mode: CompareMode, setpoint_mode: str, params: HelicopterParams, noise: Noise,
                 t_ns: np.ndarray | None = None, signals: Collection[str] | None = None) -> SimBatch:
        (x,) = setpoints.values()  # a handful of signals: every one is kept
        return loop.simulate_helicopter(x, h0, runs, params=params, mode=mode, noise=noise, t_ns=t_ns)

    def paper_filter(name: str) -> FilterSpec:
        return {"mcs": parse_filter_spec(f"mcs:h={pid.MCS_H}"),
                "fd": parse_filter_spec("fd:tau=0")}.get(name, parse_filter_spec(name))

    return PlantDef(
        name="helicopter", summary="1-DOF helicopter (the paper's Sec. IV rig), PID at 200 Hz",
        rate_hz=200.0, modes=("",), axes=lambda _mode: ("angle",),
        gain_docs={"kp": "proportional gain, 1/reading", "ki": "integral gain, 1/(reading s)",
                   "kd": "derivative gain, s/reading"},
        params_type=HelicopterParams, simulate=simulate, paper_runs=loop.paper_runs,
        paper_filter=paper_filter, response=lambda _axis: "reading", reference=lambda _axis: "reference",
        commands=("command", "duty"), command=lambda _axis: "command",
        command_limits=(pid.U_MIN, pid.U_MAX), signal_docs=dict(loop.SIGNALS),
        gains=lambda run: loop.run_gains(run).as_dict(),
        channels={"state": ("reading", "angle", "theta"), "reference": ("reference", "reference_rate"),
                  "command": ("command", "duty", "saturated")})


def _quadrotor() -> PlantDef:
    from ..controllers import cascade
    from ..plants.quadrotor import QuadrotorParams
    from . import quadrotor_loop as loop

    def simulate(setpoints: Mapping[str, np.ndarray], h0: float, runs: Sequence[Run], *,
                 mode: CompareMode, setpoint_mode: str, params: QuadrotorParams, noise: Noise,
                 t_ns: np.ndarray | None = None, signals: Collection[str] | None = None) -> SimBatch:
        return loop.simulate_quadrotor(setpoints, h0, runs, setpoint_mode=setpoint_mode, params=params,
                                       mode=mode, noise=noise, t_ns=t_ns, signals=signals)

    return PlantDef(
        name="quadrotor", summary="Crazyflie 2.0 quadrotor (Bouabdallah model), cascaded PD+FF at 100 Hz",
        rate_hz=100.0, modes=tuple(m.value for m in loop.SetpointMode),
        axes=lambda mode: loop.AXES[loop.SetpointMode(mode)], gain_docs=dict(cascade.GAIN_DOCS),
        params_type=QuadrotorParams, simulate=simulate, paper_runs=loop.paper_runs,
        paper_filter=cascade.paper_inner_filter, response=lambda axis: axis,
        reference=lambda axis: f"ref_{axis.removesuffix('_rate')}",  # rate mode: the rate generators' q
        commands=("u1", "u2", "u3", "u4", "omega_cmd1", "omega_cmd2", "omega_cmd3", "omega_cmd4"),
        command=lambda axis: {"roll": "u2", "pitch": "u3", "yaw": "u4", "z": "u1",
                              "x": "cmd_pitch_des", "y": "cmd_roll_des",
                              "roll_rate": "u2", "pitch_rate": "u3", "yaw_rate": "u4"}[axis],
        gains=lambda run: dataclasses.asdict(loop.run_gains(run)),
        channels={"state": tuple(n for n in loop.SIGNALS if n not in _QUAD_NOT_STATE
                                 and not n.startswith(("ref_", "omega_cmd", "cmd_", "u"))),
                  "reference": tuple(n for n in loop.SIGNALS if n.startswith(("ref_", "cmd_"))),
                  "command": (*(n for n in loop.SIGNALS if n.startswith(("u", "omega_cmd"))), "saturated")},
        signal_docs=dict(loop.SIGNALS), default_params=QuadrotorParams(kinematics="exact"))


_QUAD_NOT_STATE = ("saturated",)


def _rate_twin() -> PlantDef:
    from ..plants.rate_twin import AXES, RateTwinParams
    from . import rate_twin_loop as loop

    def simulate(setpoints: Mapping[str, np.ndarray], h0: float, runs: Sequence[Run], *,
                 mode: CompareMode, setpoint_mode: str, params: RateTwinParams, noise: Noise,
                 t_ns: np.ndarray | None = None, signals: Collection[str] | None = None,
                 initial: Mapping[str, float] | None = None) -> SimBatch:
        return loop.simulate_rate_twin(setpoints, h0, runs, params=params, mode=mode, noise=noise, t_ns=t_ns,
                                       initial=initial, signals=signals)

    def paper_filter(name: str) -> FilterSpec:
        return {"mcs": parse_filter_spec("mcs:ratio=0.06"),
                "fd": parse_filter_spec("fd:tau=0")}.get(name, parse_filter_spec(name))

    return PlantDef(
        name="quadrotor-rate",
        summary="your multicopter's rate loop: PX4's rate controller on a twin fitted from its log (fit)",
        rate_hz=250.0, modes=("rate",), axes=lambda _mode: loop.RATE_AXES, gain_docs=dict(loop.GAIN_DOCS),
        params_type=RateTwinParams, simulate=simulate, paper_runs=loop.paper_runs, paper_filter=paper_filter,
        response=lambda axis: axis, reference=lambda axis: f"ref_{axis}",
        commands=tuple(f"u_{a}" for a in AXES), command=lambda axis: f"u_{axis.removesuffix('_rate')}",
        gains=lambda run: {"kff": loop.run_kff(run)}, signal_docs=dict(loop.SIGNALS),
        command_limits=(-1.0, 1.0),  # the mixer's normalized range (the twin's default output_limit)
        channels={"state": tuple(f"{a}_rate" for a in AXES),
                  "reference": tuple(n for a in AXES for n in (f"ref_{a}_rate", f"ref_{a}_acc")),
                  "command": tuple(n for a in AXES for n in (f"u_{a}", f"i_{a}"))},
        log_frame=True, params_note=_twin_note, default_gains="the log's", rate_param="control_rate",
        px4_flight=True)


def _twin_note(path: Path) -> str:
    """The twin file's name, the log it was fitted to and its held-out figures per axis."""
    try:
        text = Path(path).read_text()
        data = tomllib.loads(text)
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return f"twin {Path(path).name}"
    first = text.splitlines()[0] if text else ""
    source = first.split(" to ", 1)[1] if " to " in first else "?"
    parts = []
    for axis, v in (data.get("validation") or {}).items():
        if isinstance(v, dict) and "r2_holdout" in v:
            verdict = "beats" if v.get("beats_baseline") else "does NOT beat"
            parts.append(f"{axis} R² {float(v['r2_holdout']):.3g} ({verdict} the baseline's "
                         f"{float(v.get('baseline_r2_holdout', float('nan'))):.3g})")
    if not parts:
        return f"twin {Path(path).name}: no validation figures (not written by fit --plant quadrotor-rate)"
    return f"twin {Path(path).name}, fitted to {source}: held out, {'; '.join(parts)}"


_FACTORIES: dict[str, Callable[[], PlantDef]] = {"helicopter": _helicopter, "quadrotor": _quadrotor,
                                                 "quadrotor-rate": _rate_twin}
PLANTS: tuple[str, ...] = tuple(_FACTORIES)
"""The registered plants' names."""


def get_plant(name: str) -> PlantDef:
    """The registered plant called ``name`` (its modules are imported here, on demand).

    Parameters
    ----------
    name : str
        ``helicopter`` or ``quadrotor``.

    Raises
    ------
    SpecError
        If there is none; the message lists the names there are.
    """
    try:
        return _FACTORIES[name]()
    except KeyError:
        raise SpecError(f"unknown plant {name!r} (known: {', '.join(PLANTS)})", where="--plant") from None


def load_plant_params(plant: Any, path: Path | None) -> Any:
    """Load a TOML file of plant parameters (a flat table of numbers) for ``plant``.

    Parameters
    ----------
    plant : PlantDef
        The plant.
    path : Path or None
        The file; None gives the defaults.

    Values are numbers in the parameter's SI unit or strings with a unit,
    ``mass = "33 g"`` (:mod:`mcs_replay.units`), and an option its choice as a
    string (the quadrotor's ``kinematics = "paper"``); the table may also sit under
    ``[helicopter]`` or ``[quadrotor]``. Missing keys keep the plant's
    :attr:`PlantDef.default_params`.

    Raises
    ------
    InputError
        If the file is missing or not TOML, or a key is unknown, a unit wrong or a value out of range.
    """
    if path is None:
        return plant.load_params(None)
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError("no such file", source=str(path)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"not a TOML file: {e}", source=str(path)) from None
    from ..units import field_units, to_si

    table = data.get(plant.name) if isinstance(data.get(plant.name), dict) else data
    units = field_units(plant.params_type)
    values = {}
    options = getattr(plant.params_type, "CHOICES", {})
    for key, value in table.items():
        if key in options:  # checked by the parameter class
            values[key] = value
            continue
        if key not in units:  # the plant's own check names the key and lists the valid ones
            return plant.load_params(table, source=str(path))
        values[key] = to_si(value, units[key], key=key, source=str(path))
    return plant.load_params(values, source=str(path))


def apply_kinematics(plant: Any, params: Any, kinematics: str | None) -> Any:
    """The plant parameters with ``--kinematics`` applied (after the parameter file).

    Parameters
    ----------
    plant : PlantDef
        The plant.
    params : object
        Its parameters, as loaded (:func:`load_plant_params`).
    kinematics : str or None
        ``paper`` or ``exact``; None: as loaded (the registry's default, or the parameter file's).

    Raises
    ------
    SpecError
        If the plant has no kinematics option or the choice is not one of its.
    """
    if kinematics is None:
        return params
    choices = getattr(plant.params_type, "CHOICES", {}).get("kinematics")
    if choices is None:
        raise SpecError(f"the {plant.name} has no kinematics option; drop --kinematics", where="--kinematics")
    if kinematics not in choices:
        raise SpecError(f"unknown kinematics {kinematics!r} ({' or '.join(choices)})", where="--kinematics")
    return replace(params, kinematics=kinematics)


def build_runs(plant: Any, specs: Sequence[str]) -> list[Run]:
    """The runs of a replay: each ``--run`` spec, or the plant's paper runs when there is none.

    A run spec with no filter parameters takes the paper's setting of that
    generator for this plant (``--run mcs`` on the helicopter is ``mcs:h=0.05``).

    Parameters
    ----------
    plant : PlantDef
        The plant.
    specs : sequence of str
        The ``--run`` arguments.
    """
    if not specs:
        return list(plant.paper_runs())
    parsed = [parse_run_spec(t, plant.gain_docs) for t in specs]
    filters = []
    for p in parsed:
        f = p.filter
        if not f.params:
            base = plant.paper_filter(f.name)
            f = replace(f, params=dict(base.params))
        filters.append(f)
    labelled = assign_labels(filters)
    return [Run(label=f.label or f.name, filter=f, gains=dict(p.gains), outer_filter=p.outer)
            for f, p in zip(labelled, parsed, strict=True)]
