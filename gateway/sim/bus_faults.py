"""Bus faults: seeded disturbances of the frames on a CAN bus, decided without a bus or a clock.

A :class:`BusFaultRule` says what happens to which frames when, in the manner of CANoe's
interaction-layer disturbances or can-utils' ``cangw`` modifications:

==================  ===========================================================================
``drop``            the frame is not forwarded
``delay``           it is forwarded ``cycles`` SYNC cycles or ``ms`` milliseconds later
``duplicate``       ``copies`` identical copies follow it
``freeze_alive``    its E2E alive counter is held at ``alive`` (default: the value of the first
                    frame the rule acts on), the CRC recomputed: an alive fault, not a CRC fault
``corrupt_crc``     its CRC byte is XORed with ``xor`` (default 0xFF)
``replace``         the physical value of ``signal`` becomes ``value``, re-encoded with a
                    correct CRC: a value fault that passes the E2E checks
``flood``           frames of id ``frame`` with ``payload`` are sent at ``rate_hz`` while the
                    rule's window is open (at most ``duration_s`` from its first frame)
==================  ===========================================================================

The schedule of a rule: the frames of its id (a DBC name such as ``ECU_Position_2``, or an
11-bit id) inside its window (``from_cycle <= cycle < until_cycle`` and ``from_s <= t <
until_s``, each bound optional), of those every ``every``-th, and of those each with
``probability``, drawn from a numpy ``Generator`` seeded with ``seed``. Rules act on a frame in
the order they are given; a dropped frame meets no later rule.

:class:`FaultInjector` applies rules frame by frame: frames and their cycle and time in, the
frames to send now and, from :meth:`FaultInjector.due`, the held and flood frames as they fall
due. It never touches a bus or a clock, so the same seed and the same frames give the same
faults, and what it did is counted per rule (:class:`RuleCounts`). Which frames it is offered,
and what ``cycle`` and ``t`` are, is the runner's business: on the embedded bus
(:func:`gateway.runtime.node.run_embedded`) every frame, the SYNC cycle ``k`` and ``k T``;
between two buses (:mod:`gateway.runtime.inject`) what it forwards, the SYNCs counted since it
started and the seconds since then.

The seeded jitter of ``hil-fdi demo --jitter/--drop`` (:class:`BusJitter`: each frame dropped,
delayed by a uniform 1..``max_delay_cycles`` cycles or sent at once) is one more rule of the
same injector, so both take one code path.

Editing a frame's bytes needs the frame layout (where the alive counter is, how a value is
encoded, where the CRC is), which lives in the DBC codec: the injector is given a
:class:`FrameEditor` (:class:`gateway.bus.codec.FrameCodec` is one) and imports no CAN library.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Final, Generic, Literal, Protocol, TypeVar

import numpy as np

from gateway.errors import ConfigError

T = TypeVar("T")

RuleKind = Literal["drop", "delay", "duplicate", "freeze_alive", "corrupt_crc", "replace", "flood"]
RULE_KINDS: Final[tuple[RuleKind, ...]] = (
    "drop",
    "delay",
    "duplicate",
    "freeze_alive",
    "corrupt_crc",
    "replace",
    "flood",
)
REMOVING_KINDS: Final[tuple[RuleKind, ...]] = ("drop", "delay")
"""Kinds that take a frame off the bus for a while or for good: only a node that forwards the
frames (a gateway between two buses, or the embedded bus itself) can do that."""
MODIFYING_KINDS: Final[tuple[RuleKind, ...]] = ("freeze_alive", "corrupt_crc", "replace")

MAX_STANDARD_ID: Final = 0x7FF
MAX_PAYLOAD: Final = 8
TIME_TOLERANCE: Final = 1e-9
"""s: a due time this close counts as reached (times are float seconds: ``k * T + d`` and
``(k + 1) * T`` need not be equal to the last bit)."""

_BLOCK = 4096
"""Uniforms drawn from a generator at a time; the stream, and so every decision, is the same
whatever the block size."""

_KIND_FIELDS: Final[dict[RuleKind, frozenset[str]]] = {
    "drop": frozenset(),
    "delay": frozenset({"cycles", "ms"}),
    "duplicate": frozenset({"copies"}),
    "freeze_alive": frozenset({"alive"}),
    "corrupt_crc": frozenset({"xor"}),
    "replace": frozenset({"signal", "value"}),
    "flood": frozenset({"rate_hz", "payload", "duration_s"}),
}
_SCHEDULE_FIELDS: Final = frozenset(
    {"from_cycle", "until_cycle", "from_s", "until_s", "every", "probability", "seed"}
)
RULE_FIELDS: Final = frozenset(
    {"kind", "frame"} | _SCHEDULE_FIELDS | set().union(*_KIND_FIELDS.values())
)
"""Every field a rule may have (a loader refuses others)."""


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True, slots=True, kw_only=True)
class BusFaultRule:
    """One bus fault: what happens (``kind``) to which frames (``frame``) and when.

    The kinds and their fields are in the module docstring. A field another kind uses must
    be left unset (``None``), so a rule never carries a value that does nothing.

    Attributes
    ----------
    kind
        One of :data:`RULE_KINDS`.
    frame
        The frame id (0..0x7FF) or its name in the DBC (``"ECU_Position_2"``); for ``flood``
        the id sent (any 11-bit id, e.g. a higher-priority one than every rig frame).
    from_cycle, until_cycle
        The window in SYNC cycles, ``from_cycle <= cycle < until_cycle`` (each optional).
    from_s, until_s
        The window in seconds of the run, ``from_s <= t < until_s`` (each optional).
    every
        Of the frames in the window, the 1st, the ``every + 1``-th, ... (>= 1).
    probability
        Of those, each with this probability (in (0, 1]), drawn with ``seed`` (>= 0).
    cycles, ms
        ``delay``: by this many SYNC cycles (>= 1) or milliseconds (> 0), exactly one of them.
    copies
        ``duplicate``: copies sent right after the frame (>= 1, default 1).
    alive
        ``freeze_alive``: the value to hold (default: the first frame's own).
    xor
        ``corrupt_crc``: XORed into the CRC byte (1..255, default 0xFF).
    signal, value
        ``replace``: the DBC signal and its new physical value (both required).
    rate_hz, payload, duration_s
        ``flood``: frames per second (required), their data bytes (0..8 bytes, default eight
        zero bytes) and the longest flood from its first frame (optional).
    """

    kind: RuleKind
    frame: int | str
    from_cycle: int | None = None
    until_cycle: int | None = None
    from_s: float | None = None
    until_s: float | None = None
    every: int = 1
    probability: float = 1.0
    seed: int = 0
    cycles: int | None = None
    ms: float | None = None
    copies: int | None = None
    alive: int | None = None
    xor: int | None = None
    signal: str | None = None
    value: float | None = None
    rate_hz: float | None = None
    payload: bytes | None = None
    duration_s: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in RULE_KINDS:
            raise ConfigError(
                f"bus_faults.kind: expected one of {list(RULE_KINDS)}, got {self.kind!r}"
            )
        frame = self.frame
        if isinstance(frame, str):
            if not frame:
                raise ConfigError("bus_faults.frame: expected a frame name or id, got ''")
        elif not (_is_int(frame) and 0 <= frame <= MAX_STANDARD_ID):
            raise ConfigError(
                f"bus_faults.frame: expected a DBC frame name or an 11-bit id"
                f" 0..0x{MAX_STANDARD_ID:X}, got {frame!r}"
            )
        where = f"bus_faults.{self.label}"
        for name in ("from_cycle", "until_cycle"):
            value = getattr(self, name)
            if value is not None and not (_is_int(value) and value >= 0):
                raise ConfigError(f"{where}.{name}: expected an integer >= 0, got {value!r}")
        for name in ("from_s", "until_s"):
            value = getattr(self, name)
            if value is not None and not (_is_number(value) and value >= 0):
                raise ConfigError(f"{where}.{name}: expected a time >= 0 s, got {value!r}")
        for low, high in (("from_cycle", "until_cycle"), ("from_s", "until_s")):
            start, end = getattr(self, low), getattr(self, high)
            if start is not None and end is not None and end <= start:
                raise ConfigError(
                    f"{where}.{high}: expected more than {low} = {start!r}, got {end!r}"
                )
        if not (_is_int(self.every) and self.every >= 1):
            raise ConfigError(f"{where}.every: expected an integer >= 1, got {self.every!r}")
        if not (_is_number(self.probability) and 0.0 < self.probability <= 1.0):
            raise ConfigError(
                f"{where}.probability: expected a number in (0, 1], got {self.probability!r}"
            )
        if not (_is_int(self.seed) and self.seed >= 0):
            raise ConfigError(f"{where}.seed: expected an integer >= 0, got {self.seed!r}")
        used = _KIND_FIELDS[self.kind]
        for name in sorted(set().union(*_KIND_FIELDS.values()) - used):
            if getattr(self, name) is not None:
                raise ConfigError(
                    f"{where}.{name}: expected no {name} for kind {self.kind} (it takes"
                    f" {', '.join(sorted(used)) or 'no parameters'}), got {getattr(self, name)!r}"
                )
        self._check_parameters(where)

    def _check_parameters(self, where: str) -> None:
        kind = self.kind
        if kind == "delay":
            if (self.cycles is None) == (self.ms is None):
                raise ConfigError(
                    f"{where}: expected exactly one of cycles and ms for kind delay,"
                    f" got cycles={self.cycles!r}, ms={self.ms!r}"
                )
            if self.cycles is not None and not (_is_int(self.cycles) and self.cycles >= 1):
                raise ConfigError(f"{where}.cycles: expected an integer >= 1, got {self.cycles!r}")
            if self.ms is not None and not (_is_number(self.ms) and self.ms > 0):
                raise ConfigError(f"{where}.ms: expected a number of ms > 0, got {self.ms!r}")
        elif kind == "duplicate":
            if self.copies is not None and not (_is_int(self.copies) and self.copies >= 1):
                raise ConfigError(f"{where}.copies: expected an integer >= 1, got {self.copies!r}")
        elif kind == "freeze_alive":
            if self.alive is not None and not (_is_int(self.alive) and self.alive >= 0):
                raise ConfigError(f"{where}.alive: expected an integer >= 0, got {self.alive!r}")
        elif kind == "corrupt_crc":
            if self.xor is not None and not (_is_int(self.xor) and 1 <= self.xor <= 0xFF):
                raise ConfigError(f"{where}.xor: expected an integer 1..255, got {self.xor!r}")
        elif kind == "replace":
            if not (isinstance(self.signal, str) and self.signal):
                raise ConfigError(f"{where}.signal: expected a signal name, got {self.signal!r}")
            if self.signal == "CRC":
                raise ConfigError(
                    f"{where}.signal: expected a signal other than CRC (the CRC is recomputed;"
                    " to break it use kind corrupt_crc), got 'CRC'"
                )
            if not _is_number(self.value):
                raise ConfigError(f"{where}.value: expected a finite number, got {self.value!r}")
        elif kind == "flood":
            if not (_is_number(self.rate_hz) and self.rate_hz is not None and self.rate_hz > 0):
                raise ConfigError(
                    f"{where}.rate_hz: expected a rate in frames/s > 0, got {self.rate_hz!r}"
                )
            if self.payload is not None and not (
                isinstance(self.payload, bytes) and len(self.payload) <= MAX_PAYLOAD
            ):
                raise ConfigError(
                    f"{where}.payload: expected 0..{MAX_PAYLOAD} bytes, got {self.payload!r}"
                )
            if self.duration_s is not None and not (
                _is_number(self.duration_s) and self.duration_s > 0
            ):
                raise ConfigError(
                    f"{where}.duration_s: expected a time > 0 s, got {self.duration_s!r}"
                )
            if self.every != 1 or self.probability != 1.0:
                raise ConfigError(
                    f"{where}: expected no every/probability for kind flood (it sends at"
                    f" rate_hz), got every={self.every!r}, probability={self.probability!r}"
                )

    @property
    def label(self) -> str:
        """``kind frame`` as written, e.g. ``drop ECU_Position_2`` or ``flood 0x050``."""
        frame = self.frame if isinstance(self.frame, str) else f"0x{self.frame:03X}"
        return f"{self.kind} {frame}"

    def describe(self) -> str:
        """The rule in one line, as a summary prints it."""
        parts = [self.label]
        window = []
        if self.from_cycle is not None or self.until_cycle is not None:
            window.append(f"cycles {self.from_cycle or 0}..{_end(self.until_cycle)}")
        if self.from_s is not None or self.until_s is not None:
            window.append(f"{self.from_s or 0:g}..{_end(self.until_s)} s")
        parts += window
        if self.every != 1:
            parts.append(f"every {self.every}")
        if self.probability != 1.0:
            parts.append(f"p {self.probability:g} seed {self.seed}")
        parts += self._details()
        return ", ".join(parts)

    def _details(self) -> list[str]:
        kind = self.kind
        if kind == "delay":
            return [f"by {self.cycles} cycles" if self.cycles is not None else f"by {self.ms:g} ms"]
        if kind == "duplicate":
            return [f"copies {self.copies or 1}"]
        if kind == "freeze_alive":
            return [f"alive {'of the first frame' if self.alive is None else self.alive}"]
        if kind == "corrupt_crc":
            return [f"xor 0x{self.xor or 0xFF:02X}"]
        if kind == "replace":
            return [f"{self.signal} = {self.value:g}"]
        if kind == "flood":
            during = "" if self.duration_s is None else f" for {self.duration_s:g} s"
            return [f"{self.rate_hz:g} frames/s{during}"]
        return []


def _end(value: float | None) -> str:
    return "end" if value is None else f"{value:g}"


def _fraction(name: str, value: object) -> None:
    if not (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and 0.0 <= value <= 1.0
    ):
        raise ConfigError(f"jitter.{name}: expected a fraction in [0, 1], got {value!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class BusJitter:
    """How often frames are delayed or dropped at random (``hil-fdi demo --jitter/--drop``).

    Every frame offered, independently: dropped (never sent) with probability
    ``drop_fraction``, else delayed with probability ``delay_fraction``, else sent at once.
    A frame of cycle ``k`` delayed by ``d`` cycles (``d`` uniform in
    ``1..max_delay_cycles``) is due at cycle ``k + d``; frames due in the same cycle go out in
    the order they were held.

    Attributes
    ----------
    delay_fraction
        Fraction of the frames that are delayed, in [0, 1].
    max_delay_cycles
        Longest delay, in cycles (>= 1).
    drop_fraction
        Fraction of the frames that are never sent, in [0, 1]; with ``delay_fraction`` at
        most 1.
    seed
        Seed of the numpy ``Generator`` that decides (>= 0).
    """

    delay_fraction: float = 0.05
    max_delay_cycles: int = 5
    drop_fraction: float = 0.001
    seed: int

    def __post_init__(self) -> None:
        _fraction("delay_fraction", self.delay_fraction)
        _fraction("drop_fraction", self.drop_fraction)
        if self.delay_fraction + self.drop_fraction > 1.0:
            raise ConfigError(
                "jitter: expected delay_fraction + drop_fraction <= 1 (a frame is delayed,"
                f" dropped or on time), got {self.delay_fraction!r} + {self.drop_fraction!r}"
            )
        if not (_is_int(self.max_delay_cycles) and self.max_delay_cycles >= 1):
            raise ConfigError(
                f"jitter.max_delay_cycles: expected an integer >= 1, got {self.max_delay_cycles!r}"
            )
        if not (_is_int(self.seed) and self.seed >= 0):
            raise ConfigError(f"jitter.seed: expected an integer >= 0, got {self.seed!r}")


@dataclass(frozen=True, slots=True)
class JitterCounts:
    """What the jitter did.

    Attributes
    ----------
    offered
        Frames it decided about.
    delayed
        Frames it held back (each sent later, unless the run ended first).
    dropped
        Frames never sent.
    undelivered
        Delayed frames still held when the counts were taken (at the end of a run: due
        after its last cycle, so never sent).
    """

    offered: int
    delayed: int
    dropped: int
    undelivered: int


@dataclass(frozen=True, slots=True)
class RawFrame:
    """A frame as the injector sees it: its 11-bit id and its data bytes."""

    frame_id: int
    data: bytes


class FrameEditor(Protocol):
    """What the injector needs of the frame layout (:class:`gateway.bus.codec.FrameCodec`)."""

    def frame_id_of(self, name: str) -> int:
        """The id of the frame ``name`` (``ConfigError`` naming the known frames if none)."""
        ...

    def check_signal(self, frame_id: int, signal: str, value: float | None) -> None:
        """``ConfigError`` unless frame ``frame_id`` has ``signal`` (and ``value`` fits it)."""
        ...

    def raw_signal(self, frame_id: int, data: bytes, signal: str) -> int:
        """The raw value of ``signal`` in ``data``."""
        ...

    def with_signal(self, frame_id: int, data: bytes, signal: str, value: float) -> bytes:
        """``data`` with ``signal`` set to the physical ``value`` and a correct CRC."""
        ...

    def with_bad_crc(self, frame_id: int, data: bytes, xor: int) -> bytes:
        """``data`` with its CRC XORed with ``xor`` (``ConfigError`` for a frame without)."""
        ...


@dataclass(frozen=True, slots=True)
class RuleCounts:
    """What one rule did.

    Attributes
    ----------
    rule
        The rule (a :class:`BusFaultRule`, or the :class:`BusJitter`).
    matched
        Frames of its id inside its window.
    applied
        Of those, the ones it acted on (after ``every`` and ``probability``).
    dropped, delayed, duplicated, modified, flooded
        Frames it dropped, held back, added as copies, changed, sent as flood.
    undelivered
        Frames it held back that were still held when the counts were taken.
    """

    rule: BusFaultRule | BusJitter
    matched: int = 0
    applied: int = 0
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    modified: int = 0
    flooded: int = 0
    undelivered: int = 0

    def summary(self) -> str:
        """What it did, in words: ``matched 100, applied 50: dropped 50``."""
        done = [
            f"{name} {getattr(self, name):,}"
            for name in ("dropped", "delayed", "duplicated", "modified", "flooded")
            if getattr(self, name)
        ]
        if self.undelivered:
            done.append(f"{self.undelivered:,} still held at the end (never sent)")
        head = f"matched {self.matched:,}, applied {self.applied:,}"
        if isinstance(self.rule, BusFaultRule) and self.rule.kind == "flood":
            head = "flood"
        return f"{head}: {', '.join(done) or 'nothing done'}"


class _Uniforms:
    """Uniforms in [0, 1) from a seeded generator, ``width`` at a time, drawn in blocks."""

    def __init__(self, seed: int, width: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._width = width
        self._draws = np.empty((0, width))
        self._next = 0

    def draw(self) -> tuple[float, ...]:
        if self._next == len(self._draws):
            self._draws = self._rng.random((_BLOCK // self._width, self._width))
            self._next = 0
        row = self._draws[self._next]
        self._next += 1
        return tuple(float(x) for x in row)


@dataclass(slots=True)
class _Tally:
    matched: int = 0
    applied: int = 0
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    modified: int = 0
    flooded: int = 0


@dataclass(slots=True)
class _Active:
    """A rule with its frame id resolved, its generator and its tally."""

    rule: BusFaultRule | BusJitter
    frame_id: int | None  # None: every frame offered (the jitter of JitterInjector)
    uniforms: _Uniforms | None
    tally: _Tally = field(default_factory=_Tally)
    in_window: int = 0  # frames in the window so far (for ``every``)
    alive: int | None = None  # freeze_alive: the value held
    flood_start: float | None = None  # flood: time of its first frame
    flood_sent: int = 0
    flood_done: bool = False

    def in_schedule(self, cycle: int, t: float) -> bool:
        rule = self.rule
        assert isinstance(rule, BusFaultRule)
        return not (
            (rule.from_cycle is not None and cycle < rule.from_cycle)
            or (rule.until_cycle is not None and cycle >= rule.until_cycle)
            or (rule.from_s is not None and t < rule.from_s - TIME_TOLERANCE)
            or (rule.until_s is not None and t >= rule.until_s - TIME_TOLERANCE)
        )


@dataclass(slots=True)
class _Held(Generic[T]):
    due_cycle: int
    due_time: float
    frames: list[tuple[RawFrame, T | None]]
    rules: list[_Active]


class FaultInjector(Generic[T]):
    """Applies :class:`BusFaultRule` s (and a :class:`BusJitter`) to the frames it is offered.

    ``offer(frame, tag, cycle, t)`` for each frame the runner would send, with the cycle and
    time it is sent in: the frames to send now, each with the ``tag`` it was offered with
    (whatever the runner needs to send it: its bus, its original message). ``due(cycle, t)``,
    called at least once per cycle (the embedded bus: right after each SYNC) or whenever the
    runner wakes up: the held frames now due, then the flood frames whose time has come (tag
    ``None``). The injector never reads a clock.

    Parameters
    ----------
    rules
        The bus faults, applied to a frame in this order.
    editor
        The frame layout, to resolve frame names and to edit frames; needed by rules that
        name a frame or change one.
    jitter
        Random delays and drops after the rules, on the frames of ``jitter_ids`` (``None``:
        every frame offered).
    removes
        Whether the runner forwards the frames (``True``: a gateway between two buses, the
        embedded bus). On a single bus (``False``) the frames offered are already on it: the
        injector only adds (copies, forged copies with the changes, floods), and refuses
        rules that drop or delay, and the jitter.

    Raises
    ------
    ConfigError
        For a rule this runner cannot apply, an unknown frame name, a signal the frame does
        not have, or a value it cannot carry.
    """

    def __init__(
        self,
        rules: Sequence[BusFaultRule] = (),
        *,
        editor: FrameEditor | None = None,
        jitter: BusJitter | None = None,
        jitter_ids: frozenset[int] | None = None,
        removes: bool = True,
    ) -> None:
        self.removes = removes
        self._rules: list[_Active] = []
        for rule in rules:
            self._rules.append(self._activate(rule, editor))
        if jitter is not None:
            if not removes:
                raise ConfigError(
                    "jitter: expected a runner that forwards the frames, got a single bus"
                    " (a node cannot delay or drop another node's frame)"
                )
        self._jitter = None if jitter is None else _Active(jitter, None, _Uniforms(jitter.seed, 2))
        self._jitter_ids = jitter_ids
        self._editor = editor
        self._by_id: dict[int, list[_Active]] = {}
        for active in self._rules:
            if active.frame_id is not None and not _is_flood(active):
                self._by_id.setdefault(active.frame_id, []).append(active)
        self._floods = [a for a in self._rules if _is_flood(a)]
        self._held: list[_Held[T]] = []
        self._watched = frozenset(self._by_id) | (jitter_ids or frozenset())
        self._all = jitter is not None and jitter_ids is None

    def _jittered(self, frame_id: int) -> bool:
        return self._jitter is not None and (
            self._all or (self._jitter_ids is not None and frame_id in self._jitter_ids)
        )

    def watches(self, frame_id: int) -> bool:
        """Whether some rule (or the jitter) may act on frames of ``frame_id``; a runner need
        not offer the others (``offer`` would let them through unchanged)."""
        return self._all or frame_id in self._watched

    def _activate(self, rule: BusFaultRule, editor: FrameEditor | None) -> _Active:
        where = f"bus_faults.{rule.label}"
        if not self.removes and rule.kind in REMOVING_KINDS:
            raise ConfigError(
                f"{where}: expected a route between two buses for kind {rule.kind}, got a single"
                " bus: a node on a bus cannot remove or hold back another node's frame, it can"
                " only add frames (duplicate, freeze_alive, corrupt_crc, replace, flood)"
            )
        frame_id: int
        if isinstance(rule.frame, str):
            if editor is None:
                raise ConfigError(f"{where}.frame: expected an id (no DBC to look names up in)")
            frame_id = editor.frame_id_of(rule.frame)
        else:
            frame_id = rule.frame
        if rule.kind in MODIFYING_KINDS:
            if editor is None:
                raise ConfigError(f"{where}: expected a DBC codec to edit frames, got none")
            if rule.kind == "freeze_alive":
                editor.check_signal(frame_id, "Alive", rule.alive)
            elif rule.kind == "replace":
                assert rule.signal is not None
                editor.check_signal(frame_id, rule.signal, rule.value)
            else:
                editor.check_signal(frame_id, "CRC", None)
        uniforms = _Uniforms(rule.seed, 1) if rule.probability < 1.0 else None
        return _Active(rule, frame_id, uniforms, alive=rule.alive)

    # --- frames offered ----------------------------------------------------------------

    def offer(
        self, frame: RawFrame, tag: T, cycle: int, t: float
    ) -> list[tuple[RawFrame, T | None]]:
        """The frames to send now for ``frame``, sent in ``cycle`` at ``t`` s.

        With ``removes``, ``frame`` itself (changed as the rules say) unless dropped or
        held, then its copies; on a single bus only what is added to the frame already on
        it. An unchanged frame is returned as the same object, so the runner can send its
        original message.
        """
        rules = self._by_id.get(frame.frame_id)
        jitter = self._jitter if self._jittered(frame.frame_id) else None
        if rules is None and jitter is None:
            return [(frame, tag)] if self.removes else []
        data = frame.data
        modified = False
        copies = 0
        delay_cycles = 0
        delay_s = 0.0
        delayed_by: list[_Active] = []
        editor = self._editor
        for active in rules or ():
            rule = active.rule
            assert isinstance(rule, BusFaultRule)
            if not self._fires(active, cycle, t):
                continue
            tally = active.tally
            kind = rule.kind
            if kind == "drop":
                tally.dropped += 1
                return []
            if kind == "delay":
                if rule.cycles is not None:
                    delay_cycles += rule.cycles
                else:
                    assert rule.ms is not None
                    delay_s += rule.ms / 1e3
                tally.delayed += 1
                delayed_by.append(active)
            elif kind == "duplicate":
                n = rule.copies or 1
                copies += n
                tally.duplicated += n
            else:
                assert editor is not None
                if kind == "freeze_alive":
                    if active.alive is None:
                        active.alive = editor.raw_signal(frame.frame_id, data, "Alive")
                    data = editor.with_signal(frame.frame_id, data, "Alive", active.alive)
                elif kind == "corrupt_crc":
                    data = editor.with_bad_crc(frame.frame_id, data, rule.xor or 0xFF)
                else:
                    assert rule.signal is not None and rule.value is not None
                    data = editor.with_signal(frame.frame_id, data, rule.signal, rule.value)
                tally.modified += 1
                modified = True
        if jitter is not None:
            assert isinstance(jitter.rule, BusJitter)
            spec = jitter.rule
            assert jitter.uniforms is not None
            jitter.tally.matched += 1
            jitter.tally.applied += 1
            fate, draw = jitter.uniforms.draw()
            if fate < spec.drop_fraction:
                jitter.tally.dropped += 1
                return []
            if fate < spec.drop_fraction + spec.delay_fraction:
                most = spec.max_delay_cycles
                delay_cycles += 1 + min(int(draw * most), most - 1)
                jitter.tally.delayed += 1
                delayed_by.append(jitter)
        out = RawFrame(frame.frame_id, data) if modified else frame
        sent: list[tuple[RawFrame, T | None]] = []
        if self.removes or modified:
            sent.append((out, tag))
        sent += [(RawFrame(out.frame_id, out.data), tag) for _ in range(copies)]
        if delay_cycles or delay_s:
            self._held.append(_Held(cycle + delay_cycles, t + delay_s, sent, delayed_by))
            return []
        return sent

    def _fires(self, active: _Active, cycle: int, t: float) -> bool:
        if not active.in_schedule(cycle, t):
            return False
        rule = active.rule
        assert isinstance(rule, BusFaultRule)
        active.tally.matched += 1
        active.in_window += 1
        if (active.in_window - 1) % rule.every:
            return False
        if active.uniforms is not None and active.uniforms.draw()[0] >= rule.probability:
            return False
        active.tally.applied += 1
        return True

    # --- frames that fall due ------------------------------------------------------------

    def due(self, cycle: int, t: float) -> list[tuple[RawFrame, T | None]]:
        """The held frames due by ``cycle`` and ``t`` (in the order they were held), then the
        flood frames due by ``t`` (tag ``None``)."""
        out: list[tuple[RawFrame, T | None]] = []
        if self._held:
            keep: list[_Held[T]] = []
            for held in self._held:
                if held.due_cycle <= cycle and held.due_time <= t + TIME_TOLERANCE:
                    out += held.frames
                else:
                    keep.append(held)
            self._held = keep
        for active in self._floods:
            out += self._flood(active, cycle, t)
        return out

    def _flood(self, active: _Active, cycle: int, t: float) -> list[tuple[RawFrame, T | None]]:
        rule = active.rule
        assert isinstance(rule, BusFaultRule) and rule.rate_hz is not None
        if active.flood_done:
            return []
        if active.flood_start is None:
            if not active.in_schedule(cycle, t):
                return []
            # Timed from the window's own start when it is given in seconds (exact, however
            # seldom the runner calls), else from the first call inside the window.
            active.flood_start = rule.from_s if rule.from_s is not None else t
        if rule.until_cycle is not None and cycle >= rule.until_cycle:
            active.flood_done = True
            return []
        assert active.frame_id is not None
        payload = bytes(MAX_PAYLOAD) if rule.payload is None else rule.payload
        out: list[tuple[RawFrame, T | None]] = []
        while True:
            offset = active.flood_sent / rule.rate_hz
            when = active.flood_start + offset
            if (rule.duration_s is not None and offset >= rule.duration_s - TIME_TOLERANCE) or (
                rule.until_s is not None and when >= rule.until_s - TIME_TOLERANCE
            ):
                active.flood_done = True
                break
            if when > t + TIME_TOLERANCE:
                break
            out.append((RawFrame(active.frame_id, payload), None))
            active.flood_sent += 1
        tally = active.tally
        tally.flooded += len(out)
        tally.matched = tally.applied = tally.flooded
        return out

    def next_due(self) -> float | None:
        """The earliest time something falls due by time alone (a held frame delayed only by
        ms, the next flood frame), ``None`` if nothing; a runner that sleeps wakes up then."""
        times = [h.due_time for h in self._held]
        for active in self._floods:
            rule = active.rule
            assert isinstance(rule, BusFaultRule) and rule.rate_hz is not None
            if active.flood_start is not None and not active.flood_done:
                times.append(active.flood_start + active.flood_sent / rule.rate_hz)
            elif active.flood_start is None and rule.from_s is not None:
                times.append(rule.from_s)
        return min(times) if times else None

    # --- what it did ---------------------------------------------------------------------

    @property
    def counts(self) -> tuple[RuleCounts, ...]:
        """Per rule in order (the jitter last, if any): what it did so far."""
        undelivered: dict[int, int] = {}
        for held in self._held:
            for active in held.rules:
                undelivered[id(active)] = undelivered.get(id(active), 0) + 1
        actives = [*self._rules, *([] if self._jitter is None else [self._jitter])]
        return tuple(
            RuleCounts(
                a.rule,
                a.tally.matched,
                a.tally.applied,
                a.tally.dropped,
                a.tally.delayed,
                a.tally.duplicated,
                a.tally.modified,
                a.tally.flooded,
                undelivered.get(id(a), 0),
            )
            for a in actives
        )

    @property
    def jitter_counts(self) -> JitterCounts | None:
        """The jitter's counts in its own terms, ``None`` without jitter."""
        if self._jitter is None:
            return None
        c = self.counts[-1]
        return JitterCounts(c.matched, c.delayed, c.dropped, c.undelivered)


def _is_flood(active: _Active) -> bool:
    return isinstance(active.rule, BusFaultRule) and active.rule.kind == "flood"


__all__ = [
    "MODIFYING_KINDS",
    "REMOVING_KINDS",
    "RULE_FIELDS",
    "RULE_KINDS",
    "BusFaultRule",
    "BusJitter",
    "FaultInjector",
    "FrameEditor",
    "JitterCounts",
    "RawFrame",
    "RuleCounts",
]
