"""mountsim from Python: an EV drive unit on rubber mounts that have their own mass.

The exact small-motion model (modes, statics, frequency responses, the discrete state space the
linear engine steps), offline runs in time with a controller in the loop, and rosbag2 bags, all as
numpy arrays. Every number comes from the same Rust functions the ``mountsim`` command calls: an
offline run here equals, bit for bit, what ``mountsim run --offline`` records.

Units are SI throughout: forces in N, torques in N·m, frequencies in Hz, times in s (stamps in
ns), base axes unless a name says otherwise. A wrench is 6 numbers: force x, y, z then torque x,
y, z.

    >>> import mountsim
    >>> model = mountsim.Model("a0")
    >>> modes = model.modes()
    >>> h = model.frf("force.z", "total.force.z", [100.0, 650.0])
    >>> run = mountsim.run("b0", duration=1.0, engine="linear")
    >>> run.force.shape          # ticks × mounts × 6
"""

from __future__ import annotations

import json
import numbers
import operator
import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from ._native import (
    BagError,
    ConfigError,
    ControllerError,
    MountsimError,
    Sample,
    SimulationError,
)

__all__ = [
    "Model",
    "Modes",
    "Statics",
    "StateSpace",
    "Recording",
    "Run",
    "Series",
    "Spectrum",
    "Sample",
    "run",
    "read_bag",
    "fft",
    "builtin_models",
    "COMPONENTS",
    "MountsimError",
    "ConfigError",
    "BagError",
    "SimulationError",
    "ControllerError",
]

#: A wrench's components in its order, as the selectors name them.
COMPONENTS = ("force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z")

#: The topics an offline run records (and ``read_bag`` gathers into arrays).
MOUNT_FORCE = "/mount/force"
MOUNT_FORCE_IDEAL = "/mount/force_ideal"
TOTAL_FORCE = "/mount/total_force"
EXCITATION_APPLIED = "/excitation/applied"

PathLike = Union[str, "os.PathLike[str]"]


def builtin_models() -> List[str]:
    """The names of the built-in models (the paper's Models A, B and C)."""
    return list(_native.builtin_models())


def _looks_like_a_path(text: str) -> bool:
    return not any(c in text for c in "\n{[:") or text.endswith((".yaml", ".yml"))


@dataclass(frozen=True)
class Modes:
    """Undamped natural modes, ascending.

    ``frequency_hz[i]`` is mode i's frequency, ``label[i]`` the coordinate carrying most of its
    kinetic energy (``"drive_unit rx"``, ``"mount_2 z"``), ``participation[i]`` that share (0–1)
    and ``shape[i]`` its mass-normalised shape over :attr:`Model.coordinates`. With rubber,
    ``damped_frequency_hz`` and ``damping_ratio`` are the damped modes the time engines step.
    """

    frequency_hz: np.ndarray
    label: List[str]
    participation: np.ndarray
    shape: np.ndarray
    damped_frequency_hz: Optional[np.ndarray] = None
    damping_ratio: Optional[np.ndarray] = None

    def __len__(self) -> int:
        return len(self.frequency_hz)


@dataclass(frozen=True)
class Statics:
    """Static equilibrium under gravity.

    ``displacement`` is the pose's offset from the unloaded one over ``coordinates`` (m, rad);
    ``loads[i]`` is mount i's load on the base (force N, torque N·m about the mount, base axes).
    """

    displacement: np.ndarray
    coordinates: List[str]
    mounts: List[str]
    loads: np.ndarray


@dataclass(frozen=True)
class StateSpace:
    """The zero-order-hold plant the linear engine steps, from ``inputs`` to ``outputs``::

        x[k+1] = A x[k] + B u[k]
        y[k]   = C x[k] + D u[k] + offset

    x is the deviation from static equilibrium (zero at rest), u the inputs held through tick k
    (the drive unit's wrench components, or an actuator's), y what tick k's sample reads (ideal
    wrenches: a load cell's filter is not in it), ``dt`` the tick in s. ``A, B, C, D =
    model.discrete(4000)`` unpacks it for python-control or ``scipy.signal.dlti``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    offset: np.ndarray
    dt: float
    inputs: List[str]
    outputs: List[str]

    def __iter__(self):
        return iter((self.A, self.B, self.C, self.D))

    def step(self, u: np.ndarray, x0: Optional[np.ndarray] = None) -> np.ndarray:
        """The outputs (ticks × outputs) for inputs ``u`` (ticks × inputs), from rest or ``x0``."""
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        x = np.zeros(self.A.shape[0]) if x0 is None else np.array(x0, dtype=np.float64)
        y = np.empty((u.shape[0], self.C.shape[0]))
        for k, uk in enumerate(u):
            y[k] = self.C @ x + self.D @ uk + self.offset
            x = self.A @ x + self.B @ uk
        return y


class Model:
    """A configuration, validated, and its exact small-motion model.

    ``Model("b0")`` takes a built-in model (:func:`builtin_models`) or a YAML file's path;
    :meth:`Model.from_yaml` also takes YAML text. A configuration that is not a model raises
    :class:`ConfigError` naming the field.
    """

    def __init__(self, name_or_path: PathLike = "b0"):
        self._native = _native.Model(os.fspath(name_or_path))

    @classmethod
    def from_yaml(cls, path_or_text: PathLike, origin: str = "YAML text") -> "Model":
        """A model from a YAML file's path or from YAML text."""
        if isinstance(path_or_text, os.PathLike):
            return cls(path_or_text)
        if not isinstance(path_or_text, str):
            raise TypeError(f"expected a path or YAML text, got {type(path_or_text).__name__}")
        if os.path.exists(path_or_text) or _looks_like_a_path(path_or_text):
            return cls(path_or_text)
        return cls._wrap(_native.Model.from_yaml_text(path_or_text, origin))

    @classmethod
    def _wrap(cls, native: "_native.Model") -> "Model":
        model = cls.__new__(cls)
        model._native = native
        return model

    @property
    def name(self) -> str:
        return self._native.name

    @property
    def description(self) -> str:
        return self._native.description

    @property
    def mounts(self) -> List[str]:
        """The mounts' names, in the configuration's order (the order of every mount axis)."""
        return list(self._native.mounts)

    @property
    def coordinates(self) -> List[str]:
        """The generalised coordinates (``"drive_unit x"``, ``"mount_2 rz"``), in state order."""
        return list(self._native.coordinates)

    @property
    def rate_hz(self) -> float:
        """The output rate of runs, Hz (``simulation.rate_hz``)."""
        return self._native.rate_hz

    @property
    def has_load_cells(self) -> bool:
        return self._native.has_load_cells

    def to_yaml(self) -> str:
        """The configuration as YAML (what a recorded bag embeds)."""
        return self._native.to_yaml()

    def with_overrides(
        self,
        excitation: Union[None, str, Sequence[Mapping[str, Any]]] = None,
        rate_hz: Optional[float] = None,
    ) -> "Model":
        """This model with its excitation replaced and its output rate changed, validated again.

        ``excitation`` is a list of ``{"component": ..., "signal": {...}}`` as under
        ``excitation:`` in a configuration, as Python objects, YAML text or a YAML file's path.
        """
        return Model._wrap(self._native.with_overrides(_excitation_yaml(excitation), rate_hz))

    def modes(self) -> Modes:
        """Undamped natural modes, ascending (and with rubber the damped ones)."""
        frequency, label, participation, shape = self._native.modes()
        damped = self._native.damped_modes()
        return Modes(
            frequency,
            list(label),
            participation,
            shape,
            *(damped if damped is not None else (None, None)),
        )

    def statics(self) -> Statics:
        """Static equilibrium under gravity: displacement and each mount's load on the base."""
        displacement, loads = self._native.statics()
        return Statics(displacement, self.coordinates, self.mounts, loads)

    def frf(
        self,
        input: str,
        output: str,
        frequencies_hz: Union[float, Sequence[float], np.ndarray],
        damping: str = "structural",
    ) -> np.ndarray:
        """The complex frequency response H(f) from ``input`` to ``output``.

        ``input`` is a component on the drive unit at its centre of mass (``"torque.x"``) or an
        actuator's (``"mount_2.actuator.force.z"``); ``output`` a transmitted-force sensor
        (``"mount_1.force.z"``, ``"total.force.z"``). ``damping`` is ``"structural"`` (each
        element's loss factor, k(1 + iη): the paper's Model A), ``"viscous"`` (k + iωc, what the
        engines step where a bushing is viscous) or ``"model"`` (the configuration's own,
        fitted rubber included). The same numbers as ``mountsim frf --csv``.
        """
        given = np.asarray(frequencies_hz)
        if np.iscomplexobj(given):
            raise ValueError("frequencies_hz: complex values; frequencies are real, in Hz")
        f = np.ascontiguousarray(np.atleast_1d(np.asarray(given, dtype=np.float64)))
        if f.ndim != 1:
            raise ValueError(f"frequencies_hz: expected a 1-D sequence, got shape {f.shape}")
        values, _unit = self._native.frf(input, output, f, damping)
        return values

    def discrete(
        self,
        rate_hz: Optional[float] = None,
        inputs: Optional[Sequence[str]] = None,
        outputs: Optional[Sequence[str]] = None,
    ) -> StateSpace:
        """The zero-order-hold state space at ``rate_hz`` (default the model's rate).

        By default from the drive unit's six wrench components (``COMPONENTS``) to every
        mount's six (``"mount_1.force.x"`` … in mount order); any input and output selectors of
        :meth:`frf` may be given instead.
        """
        rate = self.rate_hz if rate_hz is None else float(rate_hz)
        inputs = list(COMPONENTS) if inputs is None else list(inputs)
        if outputs is None:
            outputs = [f"{m}.{c}" for m in self.mounts for c in COMPONENTS]
        else:
            outputs = list(outputs)
        a, b, c, d, offset, dt = self._native.discrete(rate, inputs, outputs)
        return StateSpace(a, b, c, d, offset, dt, inputs, outputs)

    def __repr__(self) -> str:
        return repr(self._native)


def _model(model: Union[Model, PathLike]) -> Model:
    return model if isinstance(model, Model) else Model(model)


def _excitation_yaml(excitation: Union[None, str, Sequence[Mapping[str, Any]]]) -> Optional[str]:
    """An excitation override as the YAML the library parses (JSON is YAML)."""
    if excitation is None:
        return None
    if isinstance(excitation, os.PathLike) or (
        isinstance(excitation, str)
        and (os.path.exists(excitation) or _looks_like_a_path(excitation))
    ):
        path = os.fspath(excitation)
        try:
            with open(path, encoding="utf-8") as f:
                return f.read()
        except OSError as e:
            raise ConfigError(f"excitation {path}: cannot read: {e.strerror}") from e
    if isinstance(excitation, str):
        return excitation
    try:
        return json.dumps(list(excitation), allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"excitation: not a list of {{component, signal}} entries: {e}") from e


@dataclass(frozen=True)
class Series:
    """One topic's WrenchStamped messages of one frame_id: stamps (ns) and wrenches (n × 6)."""

    topic: str
    frame_id: str
    stamp_ns: np.ndarray
    wrench: np.ndarray


@dataclass(frozen=True)
class Recording:
    """A run's signals as arrays, tick by tick.

    ``force[k, i]`` is mount i's transmitted wrench at tick k (what ``/mount/force`` carries:
    with load cells, what they read; ``force_ideal`` then holds the ideal wrench), ``total[k]``
    the sum over mounts with moments about the base origin, ``applied[k]`` the excitation on
    the drive unit. ``stamp_ns`` are the header stamps, ``t`` the time from the first (s).
    Arrays a bag does not have are ``None``; ``series`` keeps every WrenchStamped topic as read.
    """

    stamp_ns: np.ndarray
    t: np.ndarray
    mounts: List[str]
    force: Optional[np.ndarray]
    force_ideal: Optional[np.ndarray]
    total: Optional[np.ndarray]
    applied: Optional[np.ndarray]
    model: Optional[Model] = None
    series: Dict[Tuple[str, str], Series] = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.stamp_ns)


@dataclass(frozen=True)
class Run(Recording):
    """What :func:`run` did: the recording and the run's report."""

    ticks: int = 0
    simulated_s: float = 0.0
    wall_s: float = 0.0
    engine: str = ""
    substeps: Optional[int] = None
    messages: int = 0
    caveat: Optional[str] = None
    #: Each body's largest motion: ``{"body", "translation_m", "rotation_rad", "warning"}``.
    motion: List[Dict[str, Any]] = field(default_factory=list)
    #: With a controller: ``{"applied_on_arrival", "applied_at_stamp", "refused"}``.
    commands: Optional[Dict[str, int]] = None

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.simulated_s / max(self.wall_s, 1e-12)


def _seconds(stamp_ns: np.ndarray) -> np.ndarray:
    if len(stamp_ns) == 0:
        return np.zeros(0)
    return (stamp_ns - stamp_ns[0]).astype(np.int64) * 1e-9


def run(
    model: Union[Model, PathLike] = "b0",
    duration: float = 10.0,
    engine: str = "rapier",
    excitation: Union[None, str, Sequence[Mapping[str, Any]]] = None,
    rate_hz: Optional[float] = None,
    record: Optional[PathLike] = None,
    *,
    overwrite: bool = False,
    substeps: Union[None, int, str] = None,
    controller: Any = None,
    delay: int = 1,
    keep: bool = True,
) -> Run:
    """Simulates ``model`` offline for ``duration`` s, as ``mountsim run --offline`` does.

    ``engine`` is ``"rapier"`` or ``"linear"`` (the exact zero-order hold); ``excitation``
    replaces the configuration's (see :meth:`Model.with_overrides`), ``rate_hz`` its output
    rate, ``substeps`` its engine substeps (a number or ``"auto"``). ``record`` also writes the
    run as a rosbag2 bag in that directory (``overwrite`` replaces one there).

    ``controller`` puts a controller in the loop: ``controller.step(tick, sample)`` (or the
    callable itself) sees each tick's :class:`Sample` and answers ``None``, a dict mount →
    wrench (applied on arrival) or a list of ``(mount, stamp_ns, wrench)`` (each applied at the
    tick of its stamp, if ahead); what it answers after tick k reaches the plant ``delay`` ticks
    later (1: the next tick). An exception in it stops the run after that tick and raises
    :class:`ControllerError` naming the tick, with the exception as its cause.

    Ctrl-C stops the run cleanly (a bag being recorded is finished) and raises
    KeyboardInterrupt. Without a controller the GIL is released while Rust steps. ``keep=False``
    keeps no arrays (for long recorded runs).
    """
    m = _model(model)
    if excitation is not None or rate_hz is not None:
        m = m.with_overrides(excitation, rate_hz)
    auto = substeps == "auto"
    whole = isinstance(substeps, int) and not isinstance(substeps, bool)
    if not (substeps is None or auto or (whole and 1 <= substeps <= 1024)):
        raise ValueError(f'substeps {substeps!r}: expected a whole number 1–1024 or "auto"')
    if isinstance(delay, numbers.Integral) and not isinstance(delay, bool):
        delay = operator.index(delay)  # numpy's integers too
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 1:
        raise ValueError(f"delay {delay!r}: the transport delay is a whole number of ticks, at "
                         "least 1 tick")
    most = _native.max_delay_ticks(m.rate_hz)  # the library's bound: a second of ticks
    if delay > most:
        raise ValueError(f"delay {delay}: the transport delay must be at most {most} ticks (1 s at "
                         f"the model's {m.rate_hz:g} Hz)")
    out = _native.run(
        m._native,
        float(duration),
        engine,
        None if auto else substeps,
        auto,
        None if record is None else os.fspath(record),
        overwrite,
        controller,
        delay,
        keep,
    )
    stamp_ns = out.get("stamp_ns", np.zeros(0, dtype=np.uint64))
    for caution in [out["caveat"]] + [m_["warning"] for m_ in out["motion"]]:
        if caution:
            warnings.warn(caution, stacklevel=2)
    return Run(
        stamp_ns=stamp_ns,
        t=_seconds(stamp_ns),
        mounts=m.mounts,
        force=out.get("force"),
        force_ideal=out.get("force_ideal"),
        total=out.get("total"),
        applied=out.get("applied"),
        model=m,
        ticks=out["ticks"],
        simulated_s=out["simulated_s"],
        wall_s=out["wall_s"],
        engine=out["engine"],
        substeps=out["substeps"],
        messages=out["messages"],
        caveat=out["caveat"],
        motion=out["motion"],
        commands=out.get("commands"),
    )


def read_bag(path: PathLike, skip_damaged: bool = False) -> Recording:
    """Every WrenchStamped topic of a bag (a rosbag2 directory, an .mcap, or a Humble .db3).

    mountsim's topics are gathered as in :class:`Recording` (mounts in the embedded
    configuration's order, else in order of appearance); every topic is in ``series``. A bag
    that cannot be read raises :class:`BagError` naming the file; ``skip_damaged`` reads what is
    intact of a damaged one, each part skipped named in ``warnings``.
    """
    out = _native.read_bag(os.fspath(path), skip_damaged)
    series = {
        (topic, frame): Series(topic, frame, stamps, wrench)
        for topic, frame, stamps, wrench in out["series"]
    }
    notes = list(out["warnings"])
    model = (
        Model._wrap(_native.Model.from_yaml_text(out["config"], "the bag's configuration"))
        if out["config"] is not None
        else None
    )
    frames = [frame for (topic, frame) in series if topic == MOUNT_FORCE]
    mounts = [m for m in model.mounts if m in frames] if model is not None else frames
    stamp_ns: Optional[np.ndarray] = None

    def gathered(topic: str, names: List[str]) -> Optional[np.ndarray]:
        nonlocal stamp_ns
        parts = [series.get((topic, n)) for n in names]
        if not names or any(p is None for p in parts):
            return None
        for p in parts:
            if stamp_ns is None:
                stamp_ns = p.stamp_ns
            if not np.array_equal(p.stamp_ns, stamp_ns):
                notes.append(
                    f"{topic} ({p.frame_id}): its stamps differ from the others'; it is only in "
                    "series"
                )
                return None
        return np.stack([p.wrench for p in parts], axis=1)

    def single(topic: str) -> Optional[np.ndarray]:
        names = [frame for (t, frame) in series if t == topic]
        if len(names) != 1:
            return None
        both = gathered(topic, names)
        return None if both is None else both[:, 0]

    force = gathered(MOUNT_FORCE, mounts)
    force_ideal = gathered(MOUNT_FORCE_IDEAL, mounts)
    total = single(TOTAL_FORCE)
    applied = single(EXCITATION_APPLIED)
    stamps = stamp_ns if stamp_ns is not None else np.zeros(0, dtype=np.uint64)
    for note in notes:
        warnings.warn(note, stacklevel=2)
    return Recording(
        stamp_ns=stamps,
        t=_seconds(stamps),
        mounts=mounts,
        force=force,
        force_ideal=force_ideal,
        total=total,
        applied=applied,
        model=model,
        series=series,
        warnings=notes,
    )


@dataclass(frozen=True)
class Spectrum:
    """A Welch-averaged estimate from a bag, as ``mountsim fft`` computes it.

    With an input, ``h1`` is the H1 frequency response (output unit per input unit) and
    ``coherence`` its coherence (0–1); without one both are ``None``. ``psd`` is the output's
    one-sided power spectral density (unit²/Hz).
    """

    frequency_hz: np.ndarray
    h1: Optional[np.ndarray]
    coherence: Optional[np.ndarray]
    psd: np.ndarray
    rate_hz: float
    samples: int
    segments: int
    warnings: List[str]


def fft(
    bag: PathLike,
    output: str = "force.z",
    input: Optional[str] = None,
    mount: str = "total",
    nperseg: int = 8192,
    input_topic: str = EXCITATION_APPLIED,
    output_topic: Optional[str] = None,
    skip_damaged: bool = False,
) -> Spectrum:
    """The Welch H1 and coherence from ``input`` (a component on ``input_topic``) to what
    ``mount`` (``"total"`` or a mount's name) transmits as ``output``; without ``input``, the
    output's spectrum alone. Reads any bag :func:`read_bag` reads."""
    if isinstance(nperseg, numbers.Integral) and not isinstance(nperseg, bool):
        nperseg = operator.index(nperseg)
    # The native check names the exact range; a number no machine integer holds stops here.
    if isinstance(nperseg, bool) or not isinstance(nperseg, int) or not 0 <= nperseg < 2**63:
        raise ValueError(f"nperseg {nperseg!r}: samples per segment must be a whole number, 16 to "
                         f"{2**20}")
    out = _native.fft(
        os.fspath(bag), output, input, mount, nperseg, input_topic, output_topic, skip_damaged
    )
    for note in out["warnings"]:
        warnings.warn(note, stacklevel=2)
    with_input = input is not None
    return Spectrum(
        frequency_hz=out["frequencies_hz"],
        h1=out["h1"] if with_input else None,
        coherence=out["coherence"] if with_input else None,
        psd=out["output_psd"],
        rate_hz=out["rate_hz"],
        samples=out["samples"],
        segments=out["segments"],
        warnings=list(out["warnings"]),
    )
