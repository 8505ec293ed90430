"""Running a campaign: designs, then the calibration unit, then every other unit, resumable.

Each :class:`gateway.campaign.spec.Unit` runs in :func:`run_unit` (a plain function of picklable
values) on any :class:`concurrent.futures.Executor`: a local ``ProcessPoolExecutor`` by default,
or a Dask cluster's ``Client.get_executor()``: the same code path. Each finished unit is
written to ``<out>/units/<digest>.json``, the digest hashing the unit and everything its
result depends on (models, designs, bands, warm-up, persistence, methods); a restarted campaign
skips the units whose file is there.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, Future, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gateway.campaign.baselines import (
    Bands,
    BuiltInTest,
    DeployedFilter,
    Detector,
    KalmanInnovation,
    MethodName,
    PaperFilter,
    Record,
    SequentialDetector,
    alarm_states,
    residuals_by_method,
)
from gateway.campaign.fa_target import (
    BUDGET,
    FLOOR,
    TARGET_RATIOS,
    Exceedances,
    Scale,
    allowed_alarms,
    latch_onsets,
    level_for,
)
from gateway.campaign.metrics import alarm_onsets, fault_outcomes, lorden_bounds
from gateway.campaign.spec import (
    Campaign,
    Unit,
    calibration_units,
    check_size,
    full_scale,
    monitored_agents,
    work_units,
)
from gateway.fdi.decision import Persistence, exceedances
from gateway.fdi.sequential import CusumSettings, Whitening, fault_signature, fit_whitening
from gateway.fdi.thresholds import design_fingerprint
from gateway.model.agents import FloatArray, stable_hash
from gateway.model.lti import discretize
from gateway.model.system import PaperParameters, SystemConfig
from gateway.sim.scenario import FaultSpec, generate
from gateway.sim.simulate import simulate
from gateway.store.artifacts import (
    load_designs,
    make_design,
    output_dir,
    save_designs,
    whitening_from_dict,
    whitening_to_dict,
    write_json,
)
from gateway.synthesis.design import FilterDesign

Note = Callable[[str], None]


@dataclass(frozen=True, slots=True)
class UnitContext:
    """Everything a unit needs besides itself (sent to the workers with each unit)."""

    system: SystemConfig
    methods: tuple[MethodName, ...]
    discrete: Mapping[int, FilterDesign]
    paper: Mapping[int, FilterDesign] | None  # already discretised at the frame period
    warmup: float
    margin: float
    persistence: Persistence
    false_alarm_target: float | None = None
    scales: Mapping[str, Scale] | None = None  # the target rule's normalisation, per method
    # One Bands per swept level (:attr:`ratios`); None: this is the calibration context.
    bands: Mapping[str, tuple[Bands, ...]] | None = None
    cusum: CusumSettings = field(default_factory=CusumSettings)
    whitening: Whitening | None = None  # None: no cusum method

    @classmethod
    def for_campaign(
        cls,
        campaign: Campaign,
        system: SystemConfig,
        discrete: Mapping[int, FilterDesign],
        paper: Mapping[int, FilterDesign] | None,
        reference: Reference | None = None,
    ) -> UnitContext:
        """The calibration context of ``campaign`` (``paper`` dropped when it has no design,
        ``cusum`` when the reference has no whitening)."""
        whitening = None if reference is None else reference.whitening
        dropped = {"paper"} if paper is None else set()
        if whitening is None:
            dropped.add("cusum")
        return cls(
            system=system,
            methods=tuple(m for m in campaign.methods if m not in dropped),
            discrete=discrete,
            paper=paper,
            warmup=campaign.warmup,
            margin=campaign.margin,
            persistence=campaign.persistence,
            false_alarm_target=campaign.false_alarm_target,
            scales=None if reference is None else reference.scales,
            cusum=campaign.cusum,
            whitening=whitening,
        )

    @property
    def ratios(self) -> tuple[float, ...]:
        """The swept false-alarm targets over the campaign's (only 1 with the sup/inf rule)."""
        return (1.0,) if self.false_alarm_target is None else TARGET_RATIOS

    @property
    def main(self) -> int:
        """Index of the campaign's own target in :attr:`ratios`."""
        return self.ratios.index(1.0)

    def fingerprint(self) -> str:
        designs: dict[str, Any] = {
            "discrete": {str(i): design_fingerprint(d) for i, d in self.discrete.items()}
        }
        if self.paper is not None:
            designs["paper"] = {str(i): design_fingerprint(d) for i, d in self.paper.items()}
        bands = None
        if self.bands is not None:
            bands = {
                m: [[b.upper.tolist(), b.lower.tolist()] for b in levels]
                for m, levels in sorted(self.bands.items())
            }
        scales = None
        if self.scales is not None:
            scales = {m: s.to_dict() for m, s in sorted(self.scales.items())}
        sequential = None
        if self.whitening is not None:
            sequential = {
                "settings": _settings_key(self.cusum),
                "whitening": whitening_to_dict(self.whitening),
            }
        return stable_hash(
            {
                "model_hash": self.system.model_hash,
                "sequential": sequential,
                "methods": list(self.methods),
                "designs": designs,
                "warmup": self.warmup,
                "margin": self.margin,
                "false_alarm_target": self.false_alarm_target,
                "persistence": [self.persistence.k, self.persistence.n],
                "scales": scales,
                "bands": bands,
                "exceedances": [FLOOR, BUDGET],
            }
        )


def _settings_key(settings: CusumSettings) -> dict[str, Any]:
    return {
        "order": settings.order,
        "shifts": list(settings.shifts),
        "oscillation_hz": list(settings.oscillation_hz),
        "oscillation_time": settings.oscillation_time,
    }


def detectors(ctx: UnitContext) -> list[Detector]:
    out: list[Detector] = []
    for m in ctx.methods:
        if m == "discrete":
            out.append(DeployedFilter(ctx.discrete))
        elif m == "paper" and ctx.paper is not None:
            out.append(PaperFilter(ctx.paper))
        elif m == "bit":
            out.append(BuiltInTest(ctx.system))
        elif m == "kalman":
            out.append(KalmanInnovation.for_system(ctx.system))
        elif m == "cusum" and ctx.whitening is not None:
            warm = round(ctx.warmup / ctx.system.frame_period)
            out.append(
                SequentialDetector(
                    ctx.discrete, ctx.whitening, ctx.cusum, warm, ctx.system.frame_period
                )
            )
    return out


BATCH_RUNS = 40  # runs simulated together: vectorised over runs, memory bounded


def _records(unit: Unit, system: SystemConfig) -> Iterator[Record]:
    """The unit's runs, simulated in batches of :data:`BATCH_RUNS` seeds."""
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}
    scenario = unit.scenario()
    for start in range(0, len(unit.seeds), BATCH_RUNS):
        seeds = unit.seeds[start : start + BATCH_RUNS]
        signals = generate(scenario, system.agent_ids, system.frame_period, bounds, seeds)
        positions = simulate(system, {}, signals).positions
        yield Record(signals.t, signals.agent_ids, signals.u, positions)


def _calibrate(unit: Unit, ctx: UnitContext) -> dict[str, Any]:
    """One batch of calibration runs: every method's sup and inf per agent and, with a
    false-alarm target, its exceedances per agent (:class:`Exceedances`) on its scale."""
    warm = round(ctx.warmup / ctx.system.frame_period)
    dets = detectors(ctx)
    sup: dict[str, list[FloatArray]] = {d.name: [] for d in dets}
    inf: dict[str, list[FloatArray]] = {d.name: [] for d in dets}
    parts: dict[str, list[list[Exceedances]]] = {d.name: [] for d in dets}
    for record in _records(unit, ctx.system):
        for name, full in residuals_by_method(dets, record).items():
            r = full[warm:]
            sup[name].append(r.max(axis=(0, 1)))
            inf[name].append(r.min(axis=(0, 1)))
            if ctx.scales is not None:
                e = ctx.scales[name].normalise(r)
                parts[name].append(
                    [Exceedances.of(e[:, :, c], ctx.persistence) for c in range(e.shape[2])]
                )
    methods: dict[str, Any] = {}
    for det in dets:
        entry: dict[str, Any] = {
            "sup": np.max(sup[det.name], axis=0).tolist(),
            "inf": np.min(inf[det.name], axis=0).tolist(),
        }
        if parts[det.name]:
            by_agent = zip(*parts[det.name], strict=True)
            entry["exceedances"] = [Exceedances.merge(p).to_dict() for p in by_agent]
        methods[det.name] = entry
    return {"unit": unit.key(), "label": unit.label, "family_size": None, "methods": methods}


def run_unit(unit: Unit, ctx: UnitContext) -> dict[str, Any]:
    """Simulate the unit's runs once and rate every method on them at every swept level
    (JSON-ready result; the campaign's own level also gives whom each run blamed)."""
    if unit.kind == "calibration":
        return _calibrate(unit, ctx)
    assert ctx.bands is not None
    warm = round(ctx.warmup / ctx.system.frame_period)
    dets = detectors(ctx)
    agents = len(ctx.system.agent_ids)
    levels = range(len(ctx.ratios))
    false_alarms: dict[str, list[list[int]]] = {
        d.name: [[0] * agents for _ in levels] for d in dets
    }
    runs: dict[str, list[dict[str, Any]]] = {d.name: [] for d in dets}
    delays: dict[str, list[list[float | None]]] = {d.name: [[] for _ in levels] for d in dets}
    before_onset: dict[str, int] = {d.name: 0 for d in dets}
    for record in _records(unit, ctx.system):
        t = record.t
        for name, r in residuals_by_method(dets, record).items():
            for li in levels:
                bands = ctx.bands[name][li]
                if unit.fault is None:
                    exceed = exceedances(r, bands.upper, bands.lower)
                    exceed[:warm] = False
                    counts = [latch_onsets(exceed[:, :, c], ctx.persistence) for c in range(agents)]
                    false_alarms[name][li] = [
                        a + b for a, b in zip(false_alarms[name][li], counts, strict=True)
                    ]
                    continue
                alarm = alarm_states(r, bands, warm, ctx.persistence)
                f = unit.fault
                rows = fault_outcomes(t, alarm, record.agent_ids, f.agent, f.onset, f.end)
                delays[name][li] += [o.delay for o in rows]
                if li != ctx.main:
                    continue
                runs[name] += [
                    {"detected_at": o.detected_at, "delay": o.delay, "blamed": list(o.blamed)}
                    for o in rows
                ]
                before_onset[name] += alarm_onsets(alarm[t < f.onset])
    methods: dict[str, Any] = {}
    for det in dets:
        if unit.fault is None:
            methods[det.name] = {
                "false_alarms": false_alarms[det.name][ctx.main],
                "false_alarms_by_level": false_alarms[det.name],
                "hours": unit.hours(ctx.warmup),
            }
        else:
            methods[det.name] = {
                "runs": runs[det.name],
                "before_onset": before_onset[det.name],
                "delays_by_level": delays[det.name],
            }
    return {
        "unit": unit.key(),
        "label": unit.label,
        "family_size": unit.family_size,
        "methods": methods,
    }


@dataclass
class CampaignRun:
    """What :func:`run_campaign` did: the unit results, and what was run or reused."""

    calibration: dict[str, Any]
    results: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    executed: int = 0
    reused: int = 0
    complete: bool = True
    whitening: Whitening | None = None  # the cusum method's, when it ran
    lorden: dict[str, Any] | None = None  # metrics.lorden_bounds (target rule and cusum)
    ratios: tuple[float, ...] = (1.0,)  # the swept false-alarm targets over the campaign's


REFERENCE_RUNS = BATCH_RUNS
"""The first calibration seeds, fault-free: the cusum whitening's fit and every method's scale."""


@dataclass(frozen=True, slots=True)
class Reference:
    """What the calibration is measured against, from the first :data:`REFERENCE_RUNS`
    calibration runs: the cusum whitening (None without cusum) and each method's scale."""

    whitening: Whitening | None
    scales: dict[str, Scale]


def _reference(
    campaign: Campaign,
    system: SystemConfig,
    discrete: Mapping[int, FilterDesign],
    paper: Mapping[int, FilterDesign] | None,
    out: Path,
    note: Note,
) -> Reference:
    """The campaign's :class:`Reference`, kept in ``<out>/reference.json`` with what it was
    computed for (and recomputed when that changed)."""
    unit = Unit(
        "calibration",
        campaign.calibration.seeds[:REFERENCE_RUNS],
        campaign.calibration.duration,
        disturbance=campaign.disturbance,
    )
    designs = {"discrete": {str(i): design_fingerprint(d) for i, d in sorted(discrete.items())}}
    if paper is not None:
        designs["paper"] = {str(i): design_fingerprint(d) for i, d in sorted(paper.items())}
    key = {
        "model_hash": system.model_hash,
        "designs": designs,
        "methods": list(campaign.methods),
        "unit": unit.key(),
        "warmup": campaign.warmup,
        # The scale of the cusum statistic depends on all its settings, the whitening on
        # its order.
        "cusum": _settings_key(campaign.cusum) if "cusum" in campaign.methods else None,
    }
    path = out / "reference.json"
    if path.exists():
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("key") == key:
            w = None if data["whitening"] is None else whitening_from_dict(data["whitening"])
            scales = {m: Scale.from_dict(v) for m, v in data["scales"].items()}
            return Reference(w, scales)
    note(
        f"measuring every method's fault-free scale on the first {len(unit.seeds)} calibration"
        " runs"
        + (
            f" and fitting the cusum whitening (order {campaign.cusum.order})"
            if "cusum" in campaign.methods
            else ""
        )
    )
    warm = round(campaign.warmup / system.frame_period)
    records = list(_records(unit, system))
    # The deployed residual of each run, by the designs' identity: computed once, for the
    # whitening and for the methods' scales.
    deployed: list[dict[int, FloatArray]] = [{} for _ in records]
    whitening = None
    if "cusum" in campaign.methods:
        for record, known in zip(records, deployed, strict=True):
            known[id(discrete)] = DeployedFilter(discrete).residuals(record)
        chunks = (known[id(discrete)][warm:] for known in deployed)
        whitening = fit_whitening(chunks, campaign.cusum.order)
    ctx = UnitContext.for_campaign(campaign, system, discrete, paper, Reference(whitening, {}))
    dets = detectors(ctx)
    residuals: dict[str, list[FloatArray]] = {d.name: [] for d in dets}
    for record, known in zip(records, deployed, strict=True):
        for name, r in residuals_by_method(dets, record, known).items():
            residuals[name].append(r[warm:])
    scales = {
        d.name: Scale.of(np.concatenate(residuals.pop(d.name), axis=1), one_sided=d.one_sided)
        for d in dets
    }
    payload = {
        "key": key,
        "whitening": None if whitening is None else whitening_to_dict(whitening),
        "scales": {m: s.to_dict() for m, s in scales.items()},
    }
    write_json(path, payload)
    return Reference(whitening, scales)


def _merge_calibration(
    campaign: Campaign, ctx: UnitContext, results: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """Every method's bands from the calibration units' results (in seed order): by the sup/inf
    rule, or at each swept false-alarm target (the campaign's own gives ``upper``/``lower``)."""
    agents = len(ctx.system.agent_ids)
    hours = campaign.calibration_hours()
    methods: dict[str, Any] = {}
    for m in ctx.methods:
        entries = [r["methods"][m] for r in results]
        sup = np.max([e["sup"] for e in entries], axis=0)
        inf = np.min([e["inf"] for e in entries], axis=0)
        if ctx.false_alarm_target is None or ctx.scales is None:
            half = np.maximum(np.maximum(np.abs(sup), np.abs(inf)), np.finfo(float).tiny)
            upper, lower = sup + ctx.margin * half, inf - ctx.margin * half
            methods[m] = {"upper": upper.tolist(), "lower": lower.tolist(), "hours": hours}
            continue
        scale = ctx.scales[m]
        merged = [
            Exceedances.merge([Exceedances.from_dict(e["exceedances"][c]) for e in entries])
            for c in range(agents)
        ]
        sweep = []
        for ratio in ctx.ratios:
            target = ctx.false_alarm_target * ratio
            allowed = allowed_alarms(target, hours, agents)
            found = [level_for(ex, allowed, ctx.persistence) for ex in merged]
            upper, lower = scale.bands(np.array([f.level for f in found]))
            sweep.append(
                {
                    "ratio": ratio,
                    "target": target,
                    "upper": upper.tolist(),
                    "lower": lower.tolist(),
                    "level": [f.level for f in found],
                    "allowed": allowed,
                    "alarms_per_agent": [f.alarms for f in found],
                    "at_floor": [f.at_floor for f in found],
                }
            )
        own = sweep[ctx.main]
        methods[m] = {
            "upper": own["upper"],
            "lower": own["lower"],
            "level": own["level"],
            "allowed": own["allowed"],
            "alarms": sum(own["alarms_per_agent"]),
            "alarms_per_agent": own["alarms_per_agent"],
            "at_floor": own["at_floor"],
            "hours": hours,
            "floor": [ex.floor for ex in merged],
            "kept": [int(ex.e.size) for ex in merged],
            "sup": sup.tolist(),
            "inf": inf.tolist(),
            "sweep": sweep,
        }
    return {"methods": methods}


LINEAR_KINDS = ("step", "ramp", "oscillation", "sensor_bias")
"""Fault kinds linear in their size, whose whitened signature the plant and filter alone give
(a loss of effectiveness and a jam depend on the commands)."""


def _signatures(
    campaign: Campaign,
    system: SystemConfig,
    discrete: Mapping[int, FilterDesign],
    whitening: Whitening,
) -> dict[str, dict[str, dict[int, FloatArray]]]:
    """``[kind][size][agent]``: each linear fault's whitened signature on its agent's own
    deployed residual over the fault window, at each size of the campaign (a sensor bias's
    size is a fraction of full scale, as in the runs)."""
    fault_end = campaign.fault_end()
    end = campaign.duration if fault_end is None else min(fault_end, campaign.duration)
    cycles = round((end - campaign.onset) / system.frame_period)
    t = np.arange(cycles, dtype=np.float64) * system.frame_period
    out: dict[str, dict[str, dict[int, FloatArray]]] = {}
    for family in campaign.faults:
        if family.kind not in LINEAR_KINDS:
            continue
        for c, j in enumerate(system.agent_ids):
            unit = FaultSpec(
                agent=j,
                kind=family.kind,
                onset=0.0,
                size=1.0,
                ramp_time=family.ramp_time,
                frequency_hz=family.frequency_hz,
            )
            plant = discretize(system.models[j], system.frame_period)
            theta = fault_signature(
                discrete[j], plant, whitening, c, unit.signal(t), unit.sensor_offset(t)
            )
            scale = full_scale(system, j) if family.kind == "sensor_bias" else 1.0
            for size in family.sizes:
                by_agent = out.setdefault(family.kind, {}).setdefault(repr(size), {})
                by_agent[j] = theta * (size * scale)
    return out


def _designs(
    campaign: Campaign, system: SystemConfig, out: Path, note: Note
) -> tuple[dict[int, FilterDesign], dict[int, FilterDesign] | None, list[str]]:
    from gateway.synthesis.methods import PaperSynthesis  # noqa: PLC0415 (cvxpy is slow to import)

    notes: list[str] = []
    path = out / "design_discrete.json"
    if not path.exists():
        note("designing the deployed discrete filters")
        make_design(path, system, note)
    discrete = load_designs(path, system)
    if "paper" not in campaign.methods:
        return discrete, None, notes
    params = PaperParameters(
        alpha=campaign.paper_alpha, phi=campaign.paper_phi, lambdas=system.paper.lambdas
    )
    paper_path = out / "design_paper.json"
    if not paper_path.exists():
        note(f"designing the Theorem 1 filters (α={params.alpha:g}, φ={params.phi:g})")
        outcomes = PaperSynthesis(params).design(system, note)
        unsolved = [o.agent_id for o in outcomes if o.design is None]
        if unsolved:
            notes.append(
                f"paper: Theorem 1 infeasible at α={params.alpha:g}, φ={params.phi:g} for"
                f" agents {unsolved}: the method is not evaluated"
            )
            return discrete, None, notes
        save_designs(paper_path, {o.agent_id: o.design for o in outcomes if o.design}, system)
    paper = load_designs(paper_path, system, require_accepted=False)
    for i, d in sorted(paper.items()):
        v = d.verification
        if not v.accepted:
            notes.append(
                f"paper: the Theorem 1 design of gateway {i} (α={params.alpha:g},"
                f" φ={params.phi:g}) is TRIVIAL or rejected by verification"
                f" ({'; '.join(v.reasons)}; verified γ1={v.norms.fault:.3g},"
                f" γ2={v.norms.disturbance:.3g}, γ3={v.norms.command:.3g}); it is evaluated as"
                " designed (a threshold test does not care about the residual's scale), but it"
                " is not a deployable design"
            )
    return discrete, dict(PaperFilter.from_continuous(paper, system.frame_period).designs), notes


def _execute(
    units: Iterable[Unit],
    ctx: UnitContext,
    executor: Executor,
    unit_dir: Path,
    progress: Callable[[int, int, str], None],
    limit: int | None,
) -> tuple[list[dict[str, Any]], int, int, bool]:
    """Results of ``units`` in order; only the ones without a file are run."""
    fingerprint = ctx.fingerprint()
    units = list(units)
    paths = [unit_dir / f"{u.digest(fingerprint)}.json" for u in units]
    todo = [(u, p) for u, p in zip(units, paths, strict=True) if not p.exists()]
    reused = len(units) - len(todo)
    complete = limit is None or limit >= len(todo)
    if limit is not None:
        todo = todo[:limit]
    done = reused
    progress(done, len(units), f"{reused} reused")
    futures: dict[Future[dict[str, Any]], tuple[Unit, Path]] = {
        executor.submit(run_unit, u, ctx): (u, p) for u, p in todo
    }
    for fut in as_completed(futures):
        unit, path = futures[fut]
        write_json(path, fut.result())  # atomic: an interrupted unit never looks finished
        done += 1
        progress(done, len(units), unit.label)
    results = [json.loads(p.read_text(encoding="utf-8")) for p in paths if p.exists()]
    return results, len(todo), reused, complete


def run_campaign(
    campaign: Campaign,
    system: SystemConfig,
    out: Path,
    executor: Executor,
    *,
    progress: Callable[[int, int, str], None] | None = None,
    note: Note | None = None,
    limit: int | None = None,
) -> CampaignRun:
    """Run (or resume) ``campaign``; ``limit`` stops after that many new units (tests).

    What the campaign asks of ``system`` (its agents, the size of its batches) and its output
    directory are checked before any design or run.
    """
    monitored_agents(campaign, system)
    check_size(campaign, system)
    output_dir(out, "campaign's output directory (--out)")
    unit_dir = output_dir(out / "units", "campaign's unit results")
    say: Note = note or (lambda _: None)
    show = progress or (lambda *_: None)
    discrete, paper, notes = _designs(campaign, system, out, say)
    reference = _reference(campaign, system, discrete, paper, out, say)
    whitening = reference.whitening
    ctx = UnitContext.for_campaign(campaign, system, discrete, paper, reference)
    cal_units = calibration_units(campaign)
    cal_results, ran, reused, complete = _execute(cal_units, ctx, executor, unit_dir, show, limit)
    if len(cal_results) < len(cal_units):
        return CampaignRun({}, [], notes, ran, reused, complete=False, whitening=whitening)
    calibration = _merge_calibration(campaign, ctx, cal_results)
    write_json(out / "calibration.json", calibration)
    for m, v in calibration["methods"].items():
        if "at_floor" not in v:  # the sup/inf rule
            continue
        low = [
            f"agent {j} ({n} of {v['allowed']})"
            for j, n, floor in zip(
                system.agent_ids, v["alarms_per_agent"], v["at_floor"], strict=True
            )
            if floor
        ]
        tied = [
            f"agent {j} ({n} of {v['allowed']})"
            for j, n, floor in zip(
                system.agent_ids, v["alarms_per_agent"], v["at_floor"], strict=True
            )
            if n < v["allowed"] and not floor
        ]
        if tied:
            notes.append(
                f"{m}: {', '.join(tied)} raise fewer alarms on the calibration runs than their"
                " share: within 0.01 % below the level their bands already raise more (many"
                " separate stretches of the statistic sit at the same peak), so no level meets"
                " the share exactly and these agents run below it"
            )
        if low:
            notes.append(
                f"{m}: the level of {', '.join(low)} is at the floor of the kept exceedances"
                " (the calibration runs kept only their highest cycles): a lower level could not"
                " be judged, so these agents run below their share of the target"
            )
    if campaign.false_alarm_target is not None:
        hours = campaign.calibration_hours()
        agents = len(system.agent_ids)
        if allowed_alarms(campaign.false_alarm_target, hours, agents) == 0:
            notes.append(
                f"false_alarm_target {campaign.false_alarm_target:g}/h times {hours:.3g} h of"
                f" calibration runs over {agents} agents is below one alarm per agent: every"
                " method's bands are the narrowest with no alarm on the calibration runs; give"
                " more calibration runs to reach the target"
            )
    bands = {
        m: tuple(
            Bands(np.array(level["upper"]), np.array(level["lower"]))
            for level in v.get("sweep", [v])
        )
        for m, v in calibration["methods"].items()
    }
    ctx = dataclasses.replace(ctx, bands=bands)
    left = None if limit is None else max(limit - ran, 0)
    results, ran2, reused2, complete2 = _execute(
        work_units(campaign, system), ctx, executor, unit_dir, show, left
    )
    lorden = None
    if whitening is not None and campaign.false_alarm_target is not None:
        gain = dict(zip(system.agent_ids, whitening.gain.tolist(), strict=True))
        steps = sorted({s for f in campaign.faults if f.kind == "step" for s in f.sizes})
        lorden = lorden_bounds(
            gain,
            steps,
            _signatures(campaign, system, discrete, whitening),
            campaign.false_alarm_target,
            system.frame_period,
        )
    return CampaignRun(
        calibration,
        results,
        notes,
        ran + ran2,
        reused + reused2,
        complete and complete2,
        whitening,
        lorden,
        ctx.ratios,
    )
