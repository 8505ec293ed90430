"""Design and threshold artifacts on disk (JSON): written by ``design``/``calibrate``, read by
``simulate`` and the gateway, which refuse an artifact made for another configuration.

Every JSON file of the project (these artifacts, the campaign's unit results and summary) is
written by :func:`write_json`, atomically, through a temporary file in the target's own
directory; :func:`make_design` is the one design-verify-save of the deployed filters.
"""

from __future__ import annotations

import json
import math
import os
import uuid
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from gateway.errors import ConfigError, OutputError, SynthesisError
from gateway.fdi.decision import Persistence
from gateway.fdi.sequential import CusumSettings, Resonators, Whitening
from gateway.fdi.telemetry import FaultEpisode, SyncSummary, TimingSummary
from gateway.fdi.thresholds import GatewayCusum, GatewayThresholds, Thresholds, design_fingerprint
from gateway.model.system import SystemConfig
from gateway.store.config import read_text, shown
from gateway.synthesis.design import FilterBlock, FilterDesign, Norms, Verification, frozen

DESIGN_FORMAT = "hil-fdi-design/2"
THRESHOLDS_FORMAT = "hil-fdi-thresholds/1"
TIMING_FORMAT = "hil-fdi-timing/1"


def _float(x: float) -> float | str:
    # JSON has no inf/nan; keep them readable and reversible.
    return x if math.isfinite(x) else str(x)


def _unfloat(x: Any) -> float:
    return float(x)


def _norms(n: Norms) -> dict[str, float | str]:
    return {k: _float(v) for k, v in n.as_dict().items()}


def design_to_dict(design: FilterDesign) -> dict[str, Any]:
    v = design.verification
    return {
        "agent_id": design.agent_id,
        "method": design.method,
        "members": list(design.members),
        "dt": design.dt,
        "matrices": {
            "A": design.A.tolist(),
            "B_z": design.B_z.tolist(),
            "B_u": design.B_u.tolist(),
            "C": design.C.tolist(),
            "D_z": design.D_z.tolist(),
            "A_coast": design.A_coast.tolist(),
        },
        "reference": {"k": design.k.tolist(), "poles": design.reference_poles.tolist()},
        "blocks": [
            {"agent_id": b.agent_id, "start": b.start, "stop": b.stop, "output": b.output}
            for b in design.blocks
        ],
        "certified": _norms(design.certified),
        "verification": {
            "norms": _norms(v.norms),
            "spectral_radius": _float(v.spectral_radius),
            "stability_margin": _float(v.stability_margin),
            "trivial_objective": _float(v.trivial_objective),
            "objective": _float(v.objective),
            "margin_over_trivial": _float(v.margin_over_trivial),
            "accepted": v.accepted,
            "reasons": list(v.reasons),
        },
        "solver": design.solver,
        "status": design.status,
        "solve_time": design.solve_time,
        "model_hash": design.model_hash,
        "parameters": {k: _float(x) for k, x in design.parameters.items()},
        "notes": list(design.notes),
        "fingerprint": design_fingerprint(design),
    }


def design_from_dict(data: dict[str, Any]) -> FilterDesign:
    try:
        m = data["matrices"]
        v = data["verification"]

        def norms(d: dict[str, Any]) -> Norms:
            return Norms(*(_unfloat(d[k]) for k in ("fault", "disturbance", "command", "joint")))

        design = FilterDesign(
            method=data["method"],
            agent_id=int(data["agent_id"]),
            members=tuple(int(j) for j in data["members"]),
            dt=None if data["dt"] is None else float(data["dt"]),
            A=frozen(np.array(m["A"], dtype=float).reshape(len(m["A"]), -1)),
            B_z=frozen(np.array(m["B_z"], dtype=float).reshape(len(m["B_z"]), -1)),
            B_u=frozen(np.array(m["B_u"], dtype=float).reshape(len(m["B_u"]), -1)),
            C=frozen(m["C"]),
            D_z=frozen(m["D_z"]),
            A_coast=frozen(np.array(m["A_coast"], dtype=float).reshape(len(m["A_coast"]), -1)),
            k=frozen(data["reference"]["k"]),
            reference_poles=frozen(data["reference"]["poles"]),
            blocks=tuple(FilterBlock(**b) for b in data["blocks"]),
            certified=norms(data["certified"]),
            verification=Verification(
                norms=norms(v["norms"]),
                spectral_radius=_unfloat(v["spectral_radius"]),
                stability_margin=_unfloat(v["stability_margin"]),
                trivial_objective=_unfloat(v["trivial_objective"]),
                objective=_unfloat(v["objective"]),
                margin_over_trivial=_unfloat(v["margin_over_trivial"]),
                accepted=bool(v["accepted"]),
                reasons=tuple(v["reasons"]),
            ),
            solver=str(data["solver"]),
            status=str(data["status"]),
            solve_time=float(data["solve_time"]),
            model_hash=str(data["model_hash"]),
            parameters={k: _unfloat(x) for k, x in data.get("parameters", {}).items()},
            notes=tuple(data.get("notes", ())),
        )
    except ConfigError:
        raise
    except KeyError as exc:
        raise ConfigError(f"design artifact: malformed gateway entry: missing field {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"design artifact: malformed gateway entry ({exc})") from exc
    if "fingerprint" in data and data["fingerprint"] != design_fingerprint(design):
        raise ConfigError(
            f"design artifact: agent {design.agent_id}: the matrices do not match their"
            " fingerprint (the file was edited or corrupted)"
        )
    return design


def save_designs(path: Path, designs: dict[int, FilterDesign], system: SystemConfig) -> None:
    output_file(path, "design artifact")
    payload = {
        "format": DESIGN_FORMAT,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "frame_period": system.frame_period,
        "model_hash": system.model_hash,
        "topology": system.topology.as_dict(),
        "gateways": [design_to_dict(designs[i]) for i in sorted(designs)],
    }
    write_json(path, payload)


def output_file(path: Path, what: str = "file") -> Path:
    """Make ready to write the file ``path``: its directory is made, and a directory at
    ``path`` itself is refused (before any work is done for it).

    Raises
    ------
    OutputError
        Naming the path: it is a directory, or its directory cannot be made.
    """
    if path.is_dir():
        raise OutputError(f"{path}: expected a file name for the {what}, got a directory")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(f"{parent}: expected a directory for the {what} {path.name}, got a file")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(
            f"{parent}: cannot make the directory of the {what} {path.name} ({exc.strerror})"
        ) from exc
    return path


def output_dir(path: Path, what: str = "output directory") -> Path:
    """Make the directory ``path`` (and its parents) if needed.

    Raises
    ------
    OutputError
        Naming the path: a file is in the way, or it cannot be made (permission, full disk).
    """
    if path.exists() and not path.is_dir():
        raise OutputError(f"{path}: expected a directory for the {what}, got a file")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot make the {what} ({exc.strerror})") from exc
    return path


def write_json(path: Path, payload: Mapping[str, Any]) -> None:
    """Write ``payload`` to ``path`` as JSON, atomically (:func:`write_file`)."""
    write_file(path, json.dumps(payload, indent=1))


def write_file(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` (UTF-8), atomically.

    A reader (the gateway loading a design, a resumed campaign looking for a finished unit)
    sees the previous file or the whole new one, never half of one: the text goes to a
    temporary file of a unique name in ``path``'s own directory (the same file system, so the
    final ``os.replace`` is a rename), is flushed to the disk, and is removed again when the
    write fails.

    Raises
    ------
    OutputError
        If ``path`` is a directory, or the file cannot be written (permission, full disk):
        ``path`` is left as it was.
    """
    if path.is_dir():
        raise OutputError(f"{path}: expected a file name to write, got a directory")
    tmp = path.with_name(f"{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with tmp.open("x", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_json(path: Path, fmt: str, what: str) -> dict[str, Any]:
    text = read_text(path, what)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not a {what} file (invalid JSON: {exc})") from exc
    except RecursionError as exc:
        raise ConfigError(f"{path}: not a {what} file (JSON nested too deeply)") from exc
    if not isinstance(data, dict) or data.get("format") != fmt:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ConfigError(f"{path}: expected a {what} of format '{fmt}', got {shown(got)}")
    return data


def load_designs(
    path: Path, system: SystemConfig, *, require_accepted: bool = True
) -> dict[int, FilterDesign]:
    """Read a design artifact and check it was made for ``system``."""
    data = read_json(path, DESIGN_FORMAT, "design artifact")
    if data.get("model_hash") != system.model_hash:
        raise ConfigError(
            f"{path}: design made for model/topology hash {str(data.get('model_hash'))[:12]},"
            f" the configuration has {system.model_hash[:12]}: run 'hil-fdi design' again"
        )
    if data.get("frame_period") != system.frame_period:
        raise ConfigError(
            f"{path}: design made for a frame period of {data.get('frame_period')} s,"
            f" the configuration has {system.frame_period} s"
        )
    designs: dict[int, FilterDesign] = {}
    entries = data.get("gateways", [])
    if not isinstance(entries, list):
        raise ConfigError(f"{path}: gateways: expected a list of designs, got {shown(entries)}")
    for entry in entries:
        try:
            if not isinstance(entry, dict):
                raise ConfigError(
                    f"design artifact: expected a gateway's design, got {shown(entry)}"
                )
            d = design_from_dict(entry)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from exc
        if require_accepted and not d.accepted:
            raise ConfigError(
                f"{path}: the design of agent {d.agent_id} was rejected by its verification"
                f" ({'; '.join(d.verification.reasons)}); it cannot be deployed"
            )
        if d.members != system.topology.monitored(d.agent_id):
            raise ConfigError(
                f"{path}: agent {d.agent_id} monitors {list(d.members)} in the design,"
                f" {list(system.topology.monitored(d.agent_id))} in the configuration"
            )
        designs[d.agent_id] = d
    missing = sorted(set(system.agent_ids) - set(designs))
    if missing:
        raise ConfigError(f"{path}: no design for agents {missing}")
    return designs


def save_thresholds(path: Path, thresholds: Thresholds) -> None:
    output_file(path, "thresholds file")
    payload = {
        "format": THRESHOLDS_FORMAT,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "model_hash": thresholds.model_hash,
        "warmup": thresholds.warmup,
        "margin": thresholds.margin,
        "persistence": {"k": thresholds.persistence.k, "n": thresholds.persistence.n},
        "seeds": list(thresholds.seeds),
        "duration": thresholds.duration,
        "gateways": [
            {
                "agent_id": g.agent_id,
                "members": list(g.members),
                "upper": g.upper.tolist(),
                "lower": g.lower.tolist(),
                "observed_sup": g.observed_sup.tolist(),
                "observed_inf": g.observed_inf.tolist(),
                "design_fingerprint": g.design_fingerprint,
            }
            | ({} if g.cusum is None else {"cusum": _cusum_to_dict(g.cusum)})
            for g in (thresholds.gateways[i] for i in sorted(thresholds.gateways))
        ],
    }
    write_json(path, payload)


def whitening_to_dict(w: Whitening) -> dict[str, Any]:
    """A whitening as JSON values (the thresholds file and the campaign's reference)."""
    return {
        "order": w.order,
        "mean": w.mean.tolist(),
        "ar": w.ar.tolist(),
        "sigma": w.sigma.tolist(),
    }


def whitening_from_dict(data: Mapping[str, Any]) -> Whitening:
    return Whitening(
        mean=np.array(data["mean"], dtype=float),
        ar=np.array(data["ar"], dtype=float).reshape(int(data["order"]), -1),
        sigma=np.array(data["sigma"], dtype=float),
    )


def _cusum_to_dict(c: GatewayCusum) -> dict[str, Any]:
    oscillation = None
    if c.resonators is not None:
        oscillation = {
            "frequencies": list(c.resonators.frequencies),
            "time_constant": c.resonators.time_constant,
        }
    return whitening_to_dict(c.whitening) | {
        "shifts": list(c.shifts),
        "oscillation": oscillation,  # cycles⁻¹ and cycles
        "limit": c.limit.tolist(),
        "observed_sup": c.observed_sup.tolist(),
    }


def _cusum_from_dict(data: dict[str, Any]) -> GatewayCusum:
    whitening = whitening_from_dict(data)
    settings = CusumSettings(order=whitening.order, shifts=tuple(data["shifts"]))
    oscillation = data.get("oscillation")  # absent in files written before the resonators
    return GatewayCusum(
        whitening=whitening,
        shifts=settings.shifts,
        limit=np.array(data["limit"], dtype=float),
        observed_sup=np.array(data["observed_sup"], dtype=float),
        resonators=None
        if oscillation is None
        else Resonators(tuple(oscillation["frequencies"]), oscillation["time_constant"]),
    )


def load_thresholds(
    path: Path, system: SystemConfig, designs: dict[int, FilterDesign]
) -> Thresholds:
    """Read thresholds and check they were calibrated for these designs."""
    data = read_json(path, THRESHOLDS_FORMAT, "thresholds file")
    if data.get("model_hash") != system.model_hash:
        raise ConfigError(
            f"{path}: thresholds calibrated for another model/topology: run 'hil-fdi calibrate'"
        )
    try:
        gateways = {
            int(g["agent_id"]): GatewayThresholds(
                agent_id=int(g["agent_id"]),
                members=tuple(int(j) for j in g["members"]),
                upper=np.array(g["upper"], dtype=float),
                lower=np.array(g["lower"], dtype=float),
                observed_sup=np.array(g["observed_sup"], dtype=float),
                observed_inf=np.array(g["observed_inf"], dtype=float),
                design_fingerprint=str(g["design_fingerprint"]),
                cusum=None if g.get("cusum") is None else _cusum_from_dict(g["cusum"]),
            )
            for g in data["gateways"]
        }
        result = Thresholds(
            gateways=gateways,
            persistence=Persistence(int(data["persistence"]["k"]), int(data["persistence"]["n"])),
            warmup=float(data["warmup"]),
            margin=float(data["margin"]),
            seeds=tuple(int(s) for s in data["seeds"]),
            duration=float(data["duration"]),
            model_hash=str(data["model_hash"]),
        )
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
    except KeyError as exc:
        raise ConfigError(f"{path}: malformed thresholds file: missing field {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: malformed thresholds file ({exc})") from exc
    for i, design in designs.items():
        g = result.gateways.get(i)
        if g is None:
            raise ConfigError(f"{path}: no thresholds for agent {i}")
        if g.design_fingerprint != design_fingerprint(design):
            raise ConfigError(
                f"{path}: thresholds of agent {i} were calibrated for another design:"
                " run 'hil-fdi calibrate' again"
            )
    return result


def make_design(
    path: Path, system: SystemConfig, progress: Callable[[str], None] | None = None
) -> None:
    """Design the deployed (discrete) filter of every gateway, verify it and write the artifact.

    ``hil-fdi`` runs this when a command needs a design and none exists yet, and the
    campaign for its own copy. ``progress`` is told each step of the synthesis.

    Raises
    ------
    SynthesisError
        If a design fails its independent verification; no artifact is written then.
    """
    from gateway.synthesis.methods import DiscreteSynthesis  # noqa: PLC0415 (cvxpy: slow import)

    outcomes = DiscreteSynthesis().design(system, progress)
    rejected = [o.agent_id for o in outcomes if not o.accepted]
    if rejected:
        raise SynthesisError(f"the designs of agents {rejected} failed their verification")
    save_designs(path, {o.agent_id: o.design for o in outcomes if o.design is not None}, system)


# --- timing figures ----------------------------------------------------------------------------


def timing_path(record_dir: Path, agent_id: int) -> Path:
    """Where gateway ``agent_id`` writes its timing figures: next to its recording."""
    return record_dir / f"gateway_{agent_id}_timing.json"


def save_timing(path: Path, timing: TimingSummary | SyncSummary, source: str) -> None:
    """A gateway's (or a bus watcher's) timing figures as JSON (seconds; null: no data).

    ``source`` says who measured them (``gateway 1``, ``demo bus watcher``).
    """
    output_file(path, "timing file")
    write_json(path, {"format": TIMING_FORMAT, "measured_by": source, **timing.to_dict()})


def load_fault_episodes(path: Path) -> tuple[FaultEpisode, ...]:
    """The fault episodes of a gateway's timing file (:func:`save_timing`)."""
    data = read_json(path, TIMING_FORMAT, "timing file")
    episodes = data.get("faults")
    if not isinstance(episodes, list):
        got = type(episodes).__name__
        raise ConfigError(f"{path}: faults: expected a list of fault episodes, got {got}")
    return tuple(
        FaultEpisode.from_dict(e, f"{path}: faults.{n}")
        if isinstance(e, dict)
        else _not_an_episode(path, n, e)
        for n, e in enumerate(episodes)
    )


def _not_an_episode(path: Path, n: int, value: object) -> FaultEpisode:
    raise ConfigError(f"{path}: faults.{n}: expected a mapping, got {type(value).__name__}")
