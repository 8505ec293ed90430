"""The campaign's summary (JSON-ready), its Markdown report and its PNG figures."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gateway.campaign.fa_target import TARGET_RATIOS, allowed_alarms
from gateway.campaign.metrics import (
    NONE,
    FalseAlarmRate,
    RunOutcome,
    confusion,
    confusion_by_cell,
    delay_stats,
    detection_rate,
    isolation_accuracy,
    percent_of_runs,
    smallest_detected,
)
from gateway.campaign.run import CampaignRun
from gateway.campaign.spec import Campaign
from gateway.store.artifacts import write_file, write_json

METHOD_TITLES = {
    "discrete": "deployed discrete filter",
    "paper": "Theorem 1 filter (ZOH)",
    "bit": "BIT limit check",
    "kalman": "Kalman innovation",
    "cusum": "CUSUMs and oscillation resonators on the whitened deployed residual",
}

# What a fault kind's size is measured in (gateway/sim/scenario.py).
SIZE_UNITS = {
    "step": "cmd",
    "ramp": "cmd",
    "oscillation": "cmd",
    "loss_of_effectiveness": "lost fraction 1 - g",
    "sensor_bias": "fraction of full scale",
    "jam": "no size",
}


def size_text(size: float) -> str:
    """A size as the report writes it (``%g`` unless that would merge two sizes)."""
    text = f"{size:g}"
    return text if float(text) == size else repr(size)


def size_label(kind: str, size: float) -> str:
    """``"step 0.003 [cmd]"``: a fault kind and size with the size's unit."""
    return f"{kind} {size_text(size)} [{SIZE_UNITS.get(kind, '-')}]"


def _rows(entry: Mapping[str, Any]) -> list[RunOutcome]:
    return [
        RunOutcome(
            detected_at=r["detected_at"],
            delay=r["delay"],
            blamed=tuple(r["blamed"]),
            isolated=tuple(r["blamed"]) == (entry["agent"],),
        )
        for r in entry["runs"]
    ]


def _cell(rows: Sequence[RunOutcome]) -> dict[str, Any]:
    mean, p95 = delay_stats(rows)
    return {
        "runs": len(rows),
        "detection_rate": detection_rate(rows),
        "mean_delay": mean,
        "p95_delay": p95,
        "isolation": isolation_accuracy(rows),
        "isolation_of_detected": isolation_accuracy([r for r in rows if r.detected_at is not None]),
    }


def summarise(campaign: Campaign, agent_ids: Sequence[int], run: CampaignRun) -> dict[str, Any]:
    """Every metric of the campaign, per method, fault kind, size and agent (JSON-ready)."""
    methods = [m for m in campaign.methods if m in run.calibration.get("methods", {})]
    # (method, kind, size) -> agent -> rows
    cells: dict[tuple[str, str, float], dict[int, list[RunOutcome]]] = {}
    for res in run.results:
        if res["unit"]["kind"] != "fault":
            continue
        agent, kind = res["unit"]["fault"][0], res["unit"]["fault"][1]
        for m, entry in res["methods"].items():
            rows = _rows({"agent": agent, "runs": entry["runs"]})
            cells.setdefault((m, kind, res["family_size"]), {})[agent] = rows
    summary: dict[str, Any] = {"methods": {}}
    for m in methods:
        count, hours = 0, 0.0
        per_agent = [0] * len(agent_ids)
        for res in run.results:
            if res["unit"]["kind"] == "validation":
                entry = res["methods"][m]
                count += sum(entry["false_alarms"])
                hours += entry["hours"]
                per_agent = [a + b for a, b in zip(per_agent, entry["false_alarms"], strict=True)]
        fa = FalseAlarmRate(count, hours) if hours > 0 else None
        kinds: dict[str, Any] = {}
        all_rows: dict[int, list[RunOutcome]] = {}
        size_rows: dict[tuple[str, float], dict[int, list[RunOutcome]]] = {}
        for family in campaign.faults:
            sizes: dict[str, Any] = {}
            rates: dict[float, float] = {}
            kind_rows: list[RunOutcome] = []
            for size in family.sizes:
                by_agent = cells.get((m, family.kind, size), {})
                size_rows[family.kind, size] = dict(sorted(by_agent.items()))
                rows = [r for rs in by_agent.values() for r in rs]
                kind_rows += rows
                for j, rs in by_agent.items():
                    all_rows.setdefault(j, []).extend(rs)
                sizes[repr(size)] = _cell(rows) | {
                    "agents": {str(j): _cell(rs) for j, rs in sorted(by_agent.items())}
                }
                rates[size] = sizes[repr(size)]["detection_rate"]
            per_agent_smallest = {}
            for j in agent_ids:
                agent_rates = {
                    s: sizes[repr(s)]["agents"][str(j)]["detection_rate"]
                    for s in family.sizes
                    if str(j) in sizes[repr(s)]["agents"]
                }
                if agent_rates:
                    per_agent_smallest[str(j)] = smallest_detected(agent_rates)
            kinds[family.kind] = {
                "sizes": sizes,
                "all": _cell(kind_rows),
                "smallest95": smallest_detected(rates),
                "smallest95_by_agent": per_agent_smallest,
            }
        cal = run.calibration["methods"][m]
        summary["methods"][m] = {
            "calibration": _without_bands(cal),
            "curves": _curves(campaign, run, m),
            "false_alarms": None
            if fa is None
            else fa.to_dict()
            | {"per_agent": dict(zip([str(j) for j in agent_ids], per_agent, strict=True))},
            "kinds": kinds,
            "all": _cell([r for rs in all_rows.values() for r in rs]),
            "confusion": {str(j): row for j, row in confusion(all_rows, agent_ids).items()},
            # What the pooled matrix's rows are percentages of: each faulty agent's runs.
            "confusion_runs": {str(j): len(rs) for j, rs in sorted(all_rows.items())},
            # The same matrix per fault kind and size, keyed by size_label, with the runs of
            # each faulty agent (what a cell is a percentage of).
            "confusion_by_size": {
                size_label(kind, size): {
                    "kind": kind,
                    "size": size,
                    "unit": SIZE_UNITS.get(kind, "-"),
                    "runs": {str(j): len(rs) for j, rs in size_rows[kind, size].items()},
                    "confusion": {str(j): row for j, row in matrix.items()},
                }
                for (kind, size), matrix in confusion_by_cell(size_rows, agent_ids).items()
            },
        }
    if run.lorden is not None:
        summary["lorden"] = dict(run.lorden) | {"ratios": _lorden_ratios(summary, run.lorden)}
    return summary


def _without_bands(cal: Mapping[str, Any]) -> dict[str, Any]:
    """A method's calibration entry without its bands (they are in ``calibration.json``)."""
    out = {key: v for key, v in cal.items() if key not in ("upper", "lower", "sweep")}
    if "sweep" in cal:
        out["sweep"] = [
            {key: v for key, v in level.items() if key not in ("upper", "lower")}
            for level in cal["sweep"]
        ]
    return out


def _curves(campaign: Campaign, run: CampaignRun, method: str) -> list[dict[str, Any]] | None:
    """At each swept false-alarm target (``run.ratios``): the validated false alarms and, per
    fault kind and size (all faulty agents), the detection rate and mean/p95 delay. None with
    the sup/inf rule (one level only)."""
    if campaign.false_alarm_target is None:
        return None
    curves = []
    for li, ratio in enumerate(run.ratios):
        count, hours = 0, 0.0
        delays: dict[tuple[str, float], list[float | None]] = {}
        for res in run.results:
            entry = res["methods"].get(method)
            if entry is None:
                continue
            if res["unit"]["kind"] == "validation":
                count += sum(entry["false_alarms_by_level"][li])
                hours += entry["hours"]
            elif res["unit"]["kind"] == "fault":
                key = (res["unit"]["fault"][1], res["family_size"])
                delays.setdefault(key, []).extend(entry["delays_by_level"][li])
        cells: dict[str, dict[str, Any]] = {}
        for family in campaign.faults:
            for size in family.sizes:
                rows = [
                    RunOutcome(None if d is None else 0.0, d, (), False)
                    for d in delays.get((family.kind, size), [])
                ]
                mean, p95 = delay_stats(rows)
                cells.setdefault(family.kind, {})[repr(size)] = {
                    "runs": len(rows),
                    "detection_rate": detection_rate(rows),
                    "mean_delay": mean,
                    "p95_delay": p95,
                }
        fa = FalseAlarmRate(count, hours) if hours > 0 else None
        sweep = run.calibration.get("methods", {}).get(method, {}).get("sweep", [])
        curves.append(
            {
                "ratio": ratio,
                "target": campaign.false_alarm_target * ratio,
                # Agents whose level is at the floor of the kept exceedances (below their share).
                "at_floor": bool(li < len(sweep) and any(sweep[li]["at_floor"])),
                "false_alarms": None if fa is None else fa.to_dict(),
                "kinds": cells,
            }
        )
    return curves


def _lorden_ratios(summary: Mapping[str, Any], lorden: Mapping[str, Any]) -> dict[str, Any]:
    """Each method's mean delay over each bound (None: never detected, or no bound):
    ``steady[method][size][agent]`` (steps) and ``signature[method][kind][size][agent]``."""

    def ratio(cell: Mapping[str, Any] | None, bound: float | None) -> float | None:
        if cell is None or cell["mean_delay"] is None or bound is None:
            return None
        return float(cell["mean_delay"]) / bound

    def cell(ms: Mapping[str, Any], kind: str, size: str, j: str) -> Mapping[str, Any] | None:
        found: Mapping[str, Any] | None = (
            ms["kinds"].get(kind, {}).get("sizes", {}).get(size, {}).get("agents", {}).get(j)
        )
        return found

    steady: dict[str, Any] = {}
    signature: dict[str, Any] = {}
    for m, ms in summary["methods"].items():
        steady[m] = {
            size: {j: ratio(cell(ms, "step", size, j), b) for j, b in by_agent.items()}
            for size, by_agent in lorden["steady"].items()
        }
        signature[m] = {
            kind: {
                size: {j: ratio(cell(ms, kind, size, j), b) for j, b in by_agent.items()}
                for size, by_agent in sizes.items()
            }
            for kind, sizes in lorden["signature"].items()
        }
    return {"steady": steady, "signature": signature}


# --- Markdown -----------------------------------------------------------------------------------


def _md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _pct(v: float | None) -> str:
    return "-" if v is None or math.isnan(v) else f"{100 * v:.0f} %"


def _sec(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def _size(v: float | None) -> str:
    return "none" if v is None else f"{v:g}"


def threshold_rule(campaign: Campaign, agents: int) -> str:
    """One sentence: how every method's bands were set."""
    if campaign.false_alarm_target is None:
        return (
            f"Every method: bands = sup/inf of its residual over the calibration runs after a"
            f" {campaign.warmup:g} s warm-up, widened by {campaign.margin:.0%} of the half-band."
        )
    hours = campaign.calibration_hours()
    target = campaign.false_alarm_target
    return (
        f"Every method calibrated to the same false-alarm target, {target:g} alarm(s) per"
        f" fault-free hour (all agents together), each agent taking an equal share: on the"
        f" {hours:.3g} h of calibration runs (after a {campaign.warmup:g} s warm-up) each"
        " agent's band (its sup/inf band on the first calibration runs about that band's"
        " centre, or its sup for the one-sided Kalman and CUSUM statistics, scaled by a level"
        " of the agent's own) is the narrowest that raises at most"
        f" {allowed_alarms(target, hours, agents)} alarms (`gateway/campaign/fa_target.py`)."
        " The level is also swept over the targets"
        f" {', '.join(f'{target * r:g}' for r in TARGET_RATIOS)} per hour for the"
        " detection-against-false-alarm curves."
    )


def main_table(campaign: Campaign, summary: Mapping[str, Any]) -> str:
    """Per method and fault kind: detection at each size, FA/h, p95 delay, isolation."""
    n = max(len(f.sizes) for f in campaign.faults)
    headers = [
        "method",
        "fault",
        *[f"det. size {i + 1}" for i in range(n)],
        "FA/h (95 % bound)",
        "p95 delay s",
        "isolation",
        "isolation of detected",
    ]
    rows = []
    for m, ms in summary["methods"].items():
        fa = ms["false_alarms"]
        fa_text = "-" if fa is None else f"{fa['per_hour']:.3g} (≤ {fa['upper95_per_hour']:.3g})"
        for family in campaign.faults:
            k = ms["kinds"][family.kind]
            rates = [f"{_pct(k['sizes'][repr(s)]['detection_rate'])} @{s:g}" for s in family.sizes]
            rates += [""] * (n - len(rates))
            rows.append(
                [
                    m,
                    family.kind,
                    *rates,
                    fa_text,
                    _sec(k["all"]["p95_delay"]),
                    _pct(k["all"]["isolation"]),
                    _pct(k["all"]["isolation_of_detected"]),
                ]
            )
    return _md_table(headers, rows)


def markdown(
    campaign: Campaign,
    summary: Mapping[str, Any],
    agent_ids: Sequence[int],
    notes: Sequence[str],
    figures: Sequence[Path],
    elapsed: float | None = None,
    counts: tuple[int, int] = (0, 0),
) -> str:
    methods = list(summary["methods"])
    parts = [
        f"# Diagnosis quality campaign: {campaign.name}",
        "",
        campaign.description,
        "",
        f"System `{campaign.system}` (agents {list(agent_ids)}); runs of {campaign.duration:g} s,"
        f" fault onset {campaign.onset:g} s"
        + (
            ""
            if campaign.fault_duration is None
            else f", fault duration {campaign.fault_duration:g} s"
        )
        + f"; {campaign.fault_seeds.count} fault seeds from {campaign.fault_seeds.first},"
        f" calibration {campaign.calibration.count} fault-free runs of"
        f" {campaign.calibration.duration:g} s (seeds from {campaign.calibration.first}),"
        f" validation {campaign.validation.count} fault-free runs of"
        f" {campaign.validation.duration:g} s (seeds from {campaign.validation.first})."
        + (
            " Disturbance: band-limited Gaussian noise, σ = d_max / 3, clipped at ±d_max."
            if campaign.disturbance == "clipped"
            else " Disturbance: band-limited Gaussian noise, σ = d_max / 3, not clipped."
        ),
        threshold_rule(campaign, len(agent_ids))
        + f" Alarm when {campaign.persistence.k} of the last {campaign.persistence.n} cycles"
        " exceed. Methods: " + ", ".join(f"`{m}` ({METHOD_TITLES[m]})" for m in methods) + ".",
        "",
    ]
    if elapsed is not None:
        parts += [
            f"Wall time of this invocation: {elapsed:.0f} s ({counts[0]} units run,"
            f" {counts[1]} reused from an earlier invocation).",
            "",
        ]
    if notes:
        parts += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    parts += [
        "## Main table",
        "",
        "Detection rate at each size of the fault family (over all faulty agents and seeds),"
        " false alarms per hour of fault-free validation operation (any agent; exact"
        " one-sided 95 % Poisson bound), 95th-percentile detection delay over the detected"
        " runs, and isolation accuracy over all sizes of the family: over all runs (a missed"
        " fault is not isolated) and over the detected runs only.",
        "",
        main_table(campaign, summary),
        "",
        "## Smallest size detected in 95 % of runs",
        "",
    ]
    headers = ["method", "fault", "all agents", *[f"agent {j}" for j in agent_ids]]
    rows = []
    for m, ms in summary["methods"].items():
        for family in campaign.faults:
            k = ms["kinds"][family.kind]
            rows.append(
                [
                    m,
                    family.kind,
                    _size(k["smallest95"]),
                    *[_size(k["smallest95_by_agent"].get(str(j))) for j in agent_ids],
                ]
            )
    parts += [_md_table(headers, rows), ""]
    parts += ["## Per agent", ""]
    headers = [
        "method",
        "fault",
        "size",
        "agent",
        "detected",
        "mean delay s",
        "p95 delay s",
        "isolated",
    ]
    rows = []
    for m, ms in summary["methods"].items():
        for family in campaign.faults:
            for s in family.sizes:
                for j, c in ms["kinds"][family.kind]["sizes"][repr(s)]["agents"].items():
                    rows.append(
                        [
                            m,
                            family.kind,
                            f"{s:g}",
                            j,
                            _pct(c["detection_rate"]),
                            _sec(c["mean_delay"]),
                            _sec(c["p95_delay"]),
                            _pct(c["isolation"]),
                        ]
                    )
    parts += [_md_table(headers, rows), ""]
    parts += [
        "## False alarms",
        "",
        "Calibration: the alarms each method's final bands raise on the calibration runs (the"
        " ones the bands were fitted to), of those each agent was allowed, and each agent's"
        " level (1 = the sup/inf band of the first calibration runs; `*`: at the floor of the"
        " kept exceedances, see the notes). Validation: fault-free runs on other seeds, which"
        " the bands have not seen; the ratio is the validated rate over the target.",
        "",
    ]
    rows = []
    for m, ms in summary["methods"].items():
        fa = ms["false_alarms"]
        if fa is None:
            continue
        cal = ms["calibration"]
        levels = "-"
        cal_text = "-"
        if "alarms" in cal:
            cal_text = (
                f"{cal['alarms']} ({', '.join(str(n) for n in cal['alarms_per_agent'])}; each"
                f" ≤ {cal['allowed']}) in {cal['hours']:.3g} h"
            )
            levels = ", ".join(
                f"{v:.4g}{'*' if low else ''}"
                for v, low in zip(cal["level"], cal["at_floor"], strict=True)
            )
        target = campaign.false_alarm_target
        rows.append(
            [
                m,
                levels,
                cal_text,
                str(fa["count"]),
                f"{fa['hours']:.3g}",
                f"{fa['per_hour']:.3g}",
                f"{fa['upper95_per_hour']:.3g}",
                "-" if target is None else f"{fa['per_hour'] / target:.2f}",
                ", ".join(f"{j}: {n}" for j, n in fa["per_agent"].items()),
            ]
        )
    headers = [
        "method",
        "level per agent",
        "calibration alarms",
        "validation alarms",
        "hours",
        "per hour",
        "95 % bound",
        "over target",
        "per agent",
    ]
    parts += [
        _md_table(headers, rows),
        "",
        "## Isolation: confusion matrices (all fault kinds and sizes)",
        "",
        "Rows: the faulty agent; columns: the agents whose alarm was up during the fault"
        " (a run may blame several), `none` when no agent alarmed.",
        "",
    ]
    for m, ms in summary["methods"].items():
        cols = [*[str(j) for j in agent_ids], NONE]
        rows = [
            [f"agent {j}", *[str(ms["confusion"][str(j)][c]) for c in cols]]
            for j in agent_ids
            if str(j) in ms["confusion"]
        ]
        parts += [f"`{m}`:", "", _md_table(["true \\ blamed", *cols], rows), ""]
    parts += confusion_by_size_section(campaign, summary, agent_ids)
    parts += lorden_section(summary)
    parts += curves_section(campaign, summary)
    if figures:
        parts += ["## Figures", "", *[f"![{p.stem}]({p.name})" for p in figures], ""]
    parts += [
        "## Definitions",
        "",
        "A fault run is detected when the faulty agent's alarm is up on some cycle of the fault"
        " window; the delay is from the onset to that cycle. The blamed agents are those whose"
        " alarm was up during the window; isolated means exactly the faulty agent. Sizes are"
        " in each fault's units (`gateway/sim/scenario.py`); `sensor_bias` sizes are fractions of"
        " the agent's full-scale position; `loss_of_effectiveness` sizes are the lost fraction"
        " 1 - g; `jam` has no size. The methods share the calibration procedure and seeds;"
        " how each method's bands hold on fresh seeds is what the validation false-alarm rate"
        " measures.",
        "",
    ]
    return "\n".join(parts)


def curves_section(campaign: Campaign, summary: Mapping[str, Any]) -> list[str]:
    """Per fault kind: every method's detection and delay at each swept false-alarm target,
    against the false-alarm rate measured on the validation runs."""
    methods = {m: ms["curves"] for m, ms in summary["methods"].items() if ms.get("curves")}
    if not methods:
        return []
    parts = [
        "## Detection against validated false alarms",
        "",
        "Each method's bands set again at each target of the sweep (the same calibration runs),"
        " then rated on the same validation and fault runs: the validated false alarms per"
        " hour (exact one-sided 95 % bound) against the detection rate and the mean / p95"
        " delay (s, of the detected runs), over all faulty agents. The methods are compared at"
        " an equal false-alarm rate by reading across the rows whose validated rates match."
        " `*`: some agent's level is at the floor of the kept exceedances at that target (it"
        " runs below its share).",
        "",
    ]
    for family in campaign.faults:
        headers = [
            "method",
            "target /h",
            "validated FA/h",
            *[f"{size_label(family.kind, s)}: detected · mean · p95" for s in family.sizes],
        ]
        rows = []
        for m, curves in methods.items():
            for point in curves:
                fa = point["false_alarms"]
                cells = point["kinds"][family.kind]
                rows.append(
                    [
                        m,
                        f"{point['target']:g}{'*' if point.get('at_floor') else ''}",
                        "-"
                        if fa is None
                        else f"{fa['per_hour']:.3g} (≤ {fa['upper95_per_hour']:.3g})",
                        *[
                            f"{_pct(c['detection_rate'])} · {_sec(c['mean_delay'])} ·"
                            f" {_sec(c['p95_delay'])}"
                            for c in (cells[repr(s)] for s in family.sizes)
                        ],
                    ]
                )
        parts += [f"### {family.kind}", "", _md_table(headers, rows), ""]
    return parts


def lorden_section(summary: Mapping[str, Any]) -> list[str]:
    """Each method's mean delay on the faults linear in their size against the bounds."""
    lorden = summary.get("lorden")
    if lorden is None:
        return []
    hours = lorden["arl_cycles"] * lorden["frame_period"] / 3600.0
    parts = [
        "## Delay against Lorden's bound",
        "",
        "No test whose mean time to a false alarm is at least γ cycles can detect a shift θ of"
        " a white Gaussian residual with a mean delay below ln(γ) / (θ² / 2) cycles (Lorden"
        " 1971, asymptotically in γ). Here γ is each agent's share of the false-alarm target"
        f" ({lorden['arl_cycles']:.3g} cycles, {hours:.3g} h), and the residual is the"
        " deployed one, whitened with its own noise model fitted on fault-free runs"
        " (`gateway/fdi/sequential.py`). Two bounds:",
        "",
        "- *steady* (steps only): θ = the step's steady shift of the whitened residual, its"
        " size times the whitened gain ("
        + ", ".join(f"agent {j}: {g:.4g}" for j, g in lorden["gain"].items())
        + " per unit of residual): the bound for a change of the mean, what a test for a change"
        " of unknown size (the CUSUM bank) is measured against;",
        "- *signature*: the same count, ln(γ) = Σ θ_k² / 2, for the fault's actual whitened"
        " signature θ_k, k cycles after the onset (the plant and the filter driven by the"
        " fault alone), for the kinds linear in their size (a loss of effectiveness and a jam"
        " depend on the commands: no bound here). `> window` when the information does not"
        " reach ln(γ) within the fault window. The signature has no quantisation: a sensor"
        " bias below the position's LSB, which the bus does not carry at all, still has a"
        " bound (of about 0). Where the filter's transient at a step's onset"
        " is large against the noise at those frequencies, a test matched to that transient"
        " could be far faster than the steady bound; it would be a test for that fault"
        " shape, leaning on the model's fastest dynamics.",
        "",
        "A ratio is a method's mean delay over its detected runs divided by the bound (1 is"
        " the bound; it is asymptotic, and a mean over few runs, so a ratio a little under 1"
        " is within its error; where most runs are missed, the detected ones are the lucky"
        " few and their mean is biased low; well under 1 against *steady* at a size detected"
        " in every run means the method profited from the onset transient). The bounds are"
        " the deployed residual's; the other methods'"
        " residuals carry other noise, so for them a ratio says how far they are from what"
        " the deployed residual allows.",
        "",
    ]
    headers = [
        "method",
        "fault",
        "size",
        "agent",
        "steady bound s",
        "signature bound s",
        "mean delay s",
        "ratio to steady",
        "ratio to signature",
        "detected",
    ]

    def bound_text(v: float | None) -> str:
        return "> window" if v is None else f"{v:.4f}"

    def ratio_text(v: float | None) -> str:
        return "-" if v is None else f"{v:.3g}"

    rows = []
    ratios = lorden["ratios"]
    for m, ms in summary["methods"].items():
        for kind, sizes in lorden["signature"].items():
            for size, by_agent in sizes.items():
                for j, matched in by_agent.items():
                    cell = ms["kinds"].get(kind, {}).get("sizes", {}).get(size, {})
                    cell = cell.get("agents", {}).get(j)
                    if cell is None:
                        continue
                    steady = lorden["steady"].get(size, {}).get(j) if kind == "step" else None
                    rows.append(
                        [
                            m,
                            kind,
                            f"{float(size):g}",
                            j,
                            "-" if steady is None else f"{steady:.4f}",
                            bound_text(matched),
                            _sec(cell["mean_delay"]),
                            "-" if kind != "step" else ratio_text(ratios["steady"][m][size][j]),
                            ratio_text(ratios["signature"][m][kind][size][j]),
                            _pct(cell["detection_rate"]),
                        ]
                    )
    return [*parts, _md_table(headers, rows), ""]


def confusion_by_size_section(
    campaign: Campaign, summary: Mapping[str, Any], agent_ids: Sequence[int]
) -> list[str]:
    """The confusion matrices per fault kind and size, one table each, every method in it."""
    cols = [*[str(j) for j in agent_ids], NONE]
    parts = [
        "## Isolation per fault kind and size",
        "",
        "The matrices above, one per fault kind and size, in percent of the faulty agent's runs"
        " at that size (`runs`); a run that blames several agents counts in each of their"
        " columns, so a row can add up to more than 100 %. The pooled matrices mix the sizes:"
        " those too small to detect put all their runs in `none`.",
        "",
    ]
    headers = ["method", "faulty", "runs", *[f"agent {b}" if b != NONE else b for b in cols]]
    for family in campaign.faults:
        for size in family.sizes:
            label = size_label(family.kind, size)
            rows = []
            for m, ms in summary["methods"].items():
                cell = ms["confusion_by_size"][label]
                for j in agent_ids:
                    row = cell["confusion"].get(str(j))
                    if row is None:
                        continue
                    runs = cell["runs"][str(j)]
                    pct = percent_of_runs(row, runs)
                    rows.append([m, f"agent {j}", str(runs), *[_pct(pct[b] / 100.0) for b in cols]])
            parts += [f"### {label}", "", _md_table(headers, rows), ""]
    return parts


# --- figures ------------------------------------------------------------------------------------


def figures(
    campaign: Campaign,
    summary: Mapping[str, Any],
    agent_ids: Sequence[int],
    out: Path,
    delays: Mapping[str, Mapping[str, list[float]]],
) -> list[Path]:
    """Detection rate versus size, delay distributions and confusion matrices (PNG): pooled
    (``confusion.png``) and per fault kind and size (``confusion_by_size_<method>.png``)."""
    import matplotlib  # noqa: PLC0415 (heavy; only when a report is written)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.ticker import NullFormatter  # noqa: PLC0415

    paths: list[Path] = []
    families = campaign.faults
    methods = list(summary["methods"])
    # Each method its own marker and line style, so that methods on top of each other show.
    styles = {
        m: {"marker": "osD^vx"[n % 6], "linestyle": ("-", "--", ":", "-.")[n % 4]}
        for n, m in enumerate(methods)
    }
    fig, axes = plt.subplots(1, len(families), figsize=(3.2 * len(families), 3.4), squeeze=False)
    for ax, family in zip(axes[0], families, strict=True):
        for m, ms in summary["methods"].items():
            k = ms["kinds"][family.kind]["sizes"]
            ax.plot(
                family.sizes,
                [k[repr(s)]["detection_rate"] for s in family.sizes],
                label=m,
                fillstyle="none",
                **styles[m],
            )
        if len(family.sizes) > 1 and min(family.sizes) > 0:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks(family.sizes, [f"{s:g}" for s in family.sizes], fontsize=7)
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(family.kind, fontsize=9)
        ax.set_xlabel(f"size [{SIZE_UNITS.get(family.kind, '-')}]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("detection rate")
    axes[0][-1].legend(fontsize=7)
    fig.suptitle("Detection rate against fault size, per fault kind and method", fontsize=10)
    fig.tight_layout()
    paths.append(out / "detection_vs_size.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(
        1, len(families), figsize=(3.2 * len(families), 3.6), squeeze=False, sharey=True
    )
    for ax, family in zip(axes[0], families, strict=True):
        data = [delays.get(m, {}).get(family.kind, []) or [float("nan")] for m in methods]
        ax.boxplot(data)
        ax.set_xticks(range(1, len(methods) + 1), methods, fontsize=7, rotation=30)
        if any(x > 0 for d in data for x in d):  # no detected run: nothing to put on a log axis
            ax.set_yscale("log")
        ax.set_title(family.kind, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("detection delay [s] (detected runs)")
    fig.suptitle("Detection delay of the detected runs, per fault kind and method", fontsize=10)
    fig.tight_layout()
    paths.append(out / "delays.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(methods), figsize=(3.2 * len(methods), 3.0), squeeze=False)
    cols = [*[str(j) for j in agent_ids], NONE]
    for ax, m in zip(axes[0], methods, strict=True):
        counts = [
            [summary["methods"][m]["confusion"].get(str(j), {}).get(c, 0) for c in cols]
            for j in agent_ids
        ]
        # In percent of the faulty agent's runs (a row), with the count.
        percent = pooled_percent(summary["methods"][m], agent_ids)
        ax.imshow(percent, cmap="Blues", vmin=0, vmax=100)
        for r, row in enumerate(counts):
            for c, v in enumerate(row):
                p = percent[r][c]
                text = "-" if math.isnan(p) else f"{p:.0f}%\n({v})"
                ax.text(c, r, text, ha="center", va="center", fontsize=6)
        ax.set_xticks(range(len(cols)), [f"agent {c}" if c != NONE else c for c in cols])
        ax.set_yticks(range(len(agent_ids)), [f"agent {j}" for j in agent_ids])
        ax.tick_params(labelsize=7)
        ax.set_xlabel("blamed")
        ax.set_ylabel("faulty")
        ax.set_title(m, fontsize=9)
    fig.suptitle(
        "Isolation: which agent was blamed for each faulty one (all sizes pooled)", fontsize=10
    )
    fig.tight_layout()
    paths.append(out / "confusion.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    for m in methods:
        paths.append(_confusion_by_size_figure(plt, campaign, summary, m, agent_ids, out))
    paths += _curve_figures(plt, campaign, summary, out)
    return paths


CURVE_FIGURES = (
    ("detection_rate", "detection_vs_false_alarms.png", "detected [% of runs]"),
    ("p95_delay", "delay_vs_false_alarms.png", "p95 delay of detected runs [s]"),
)


def _size_panels(axes: Any, families: Sequence[Any]) -> Iterator[tuple[Any, Any, float]]:
    """``(panel, family, size)`` of a grid with a row per fault family and a column per size;
    the panels past a family's last size are switched off."""
    for r, family in enumerate(families):
        for c, ax in enumerate(axes[r]):
            if c >= len(family.sizes):
                ax.axis("off")
                continue
            yield ax, family, family.sizes[c]


def _curve_figures(
    plt: Any, campaign: Campaign, summary: Mapping[str, Any], out: Path
) -> list[Path]:
    """Detection rate, and p95 delay, against the validated false-alarm rate: one panel per
    fault kind (a row) and size (a column), one line per method (the level swept)."""
    methods = {m: ms["curves"] for m, ms in summary["methods"].items() if ms.get("curves")}
    if not methods:
        return []
    families = campaign.faults
    ncols = max(len(f.sizes) for f in families)
    target = campaign.false_alarm_target
    paths = []
    for field_name, filename, ylabel in CURVE_FIGURES:
        fig, axes = plt.subplots(
            len(families),
            ncols,
            figsize=(3.2 * ncols, 2.4 * len(families) + 0.8),
            squeeze=False,
            layout="constrained",
        )
        for ax, family, size in _size_panels(axes, families):
            for m, curves in methods.items():
                xs, ys = [], []
                for point in curves:
                    fa, cell = point["false_alarms"], point["kinds"][family.kind][repr(size)]
                    v = cell[field_name]
                    if fa is None or v is None or fa["per_hour"] <= 0 or math.isnan(v):
                        continue
                    xs.append(fa["per_hour"])
                    ys.append(100.0 * v if field_name == "detection_rate" else v)
                if xs:
                    ax.plot(xs, ys, marker="o", markersize=3, label=m)
            if target is not None:
                ax.axvline(target, color="grey", linestyle=":", linewidth=1)
            ax.set_xscale("log")
            if field_name == "detection_rate":
                ax.set_ylim(-3, 103)
            ax.set_title(size_label(family.kind, size), fontsize=7)
            ax.tick_params(labelsize=6)
            ax.grid(alpha=0.3)
        handles, labels = axes[0][0].get_legend_handles_labels()
        if handles:
            fig.legend(handles, labels, loc="outside upper right", fontsize=7, ncols=len(labels))
        fig.supxlabel("validated false alarms per fault-free hour (level swept)", fontsize=8)
        fig.supylabel(ylabel, fontsize=8)
        fig.suptitle(
            f"{ylabel} against validated false alarms, per fault kind and size", fontsize=9
        )
        paths.append(out / filename)
        fig.savefig(paths[-1], dpi=90)
        plt.close(fig)
    return paths


def pooled_percent(method: Mapping[str, Any], agent_ids: Sequence[int]) -> list[list[float]]:
    """A method's pooled confusion matrix in percent of each faulty agent's runs (rows:
    ``agent_ids``, NaN for an agent without runs; columns: the agents, then ``none``)."""
    cols = [*[str(j) for j in agent_ids], NONE]
    rows = []
    for j in agent_ids:
        runs = method.get("confusion_runs", {}).get(str(j), 0)
        pct = percent_of_runs(method["confusion"].get(str(j), dict.fromkeys(cols, 0)), runs)
        rows.append([pct[c] for c in cols])
    return rows


def _faulty_agents(
    campaign: Campaign, summary: Mapping[str, Any], agent_ids: Sequence[int]
) -> list[int]:
    """The agents that had fault runs (the campaign's agents when there were none)."""
    had = {
        j
        for ms in summary["methods"].values()
        for c in ms["confusion_by_size"].values()
        for j in c["runs"]
    }
    chosen = [j for j in agent_ids if str(j) in had]
    return chosen or list(campaign.agents or agent_ids)


def _confusion_by_size_figure(
    plt: Any,
    campaign: Campaign,
    summary: Mapping[str, Any],
    method: str,
    agent_ids: Sequence[int],
    out: Path,
) -> Path:
    """One method's confusion matrix per fault kind (a row of panels) and size (a column)."""
    cells = summary["methods"][method]["confusion_by_size"]
    families = campaign.faults
    ncols = max(len(f.sizes) for f in families)
    faulty = _faulty_agents(campaign, summary, agent_ids)
    cols = [*[str(j) for j in agent_ids], NONE]
    fig, axes = plt.subplots(
        len(families),
        ncols,
        figsize=(
            max(4.8, 0.55 * len(cols) * ncols + 1.4),
            (0.3 * len(faulty) + 1.0) * len(families) + 0.8,
        ),
        squeeze=False,
        layout="constrained",
    )
    image = None
    for ax, family, size in _size_panels(axes, families):
        cell = cells[size_label(family.kind, size)]
        percent = np.full((len(faulty), len(cols)), np.nan)
        for i, j in enumerate(faulty):
            runs = cell["runs"].get(str(j), 0)
            row = cell["confusion"].get(str(j))
            if row is not None:
                pct = percent_of_runs(row, runs)
                percent[i] = [pct[b] for b in cols]
        image = ax.imshow(percent, cmap="Blues", vmin=0, vmax=100, aspect="auto")
        for i in range(len(faulty)):
            for k in range(len(cols)):
                v = percent[i, k]
                ax.text(
                    k,
                    i,
                    "-" if np.isnan(v) else f"{v:.0f}%",
                    ha="center",
                    va="center",
                    fontsize=6,
                    color="white" if v > 60 else "black",
                )
        ax.set_xticks(range(len(cols)), [f"agent {b}" if b != NONE else b for b in cols])
        ax.set_yticks(range(len(faulty)), [f"agent {j}" for j in faulty])
        ax.tick_params(labelsize=6, length=0)
        ax.tick_params(axis="x", labelrotation=45)
        ax.set_title(
            f"{family.kind}\n{size_text(size)} [{SIZE_UNITS.get(family.kind, '-')}]",
            fontsize=7,
        )
    fig.supxlabel("blamed (alarm up during the fault)", fontsize=8)
    fig.supylabel("faulty agent", fontsize=8)
    fig.suptitle(
        f"Isolation of {method} ({METHOD_TITLES.get(method, method)})\nper fault kind and size,"
        " in % of the faulty agent's runs",
        fontsize=9,
    )
    if image is not None:
        bar = fig.colorbar(image, ax=axes, shrink=0.6, aspect=30)
        bar.set_label("% of the faulty agent's runs", fontsize=7)
        bar.ax.tick_params(labelsize=6)
    path = out / f"confusion_by_size_{method}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def delays_by_kind(run: CampaignRun) -> dict[str, dict[str, list[float]]]:
    """Delays of detected runs per method and fault kind (for the figures)."""
    out: dict[str, dict[str, list[float]]] = {}
    for res in run.results:
        if res["unit"]["kind"] != "fault":
            continue
        kind = res["unit"]["fault"][1]
        for m, entry in res["methods"].items():
            out.setdefault(m, {}).setdefault(kind, []).extend(
                r["delay"] for r in entry["runs"] if r["delay"] is not None
            )
    return out


def write_report(
    campaign: Campaign,
    agent_ids: Sequence[int],
    run: CampaignRun,
    out: Path,
    elapsed: float | None = None,
) -> tuple[Path, dict[str, Any]]:
    """``summary.json``, the PNG figures and ``report.md`` in ``out``."""
    summary = summarise(campaign, agent_ids, run)
    write_json(out / "summary.json", summary)
    pngs = figures(campaign, summary, agent_ids, out, delays_by_kind(run))
    path = out / "report.md"
    write_file(
        path,
        markdown(
            campaign, summary, agent_ids, run.notes, pngs, elapsed, (run.executed, run.reused)
        ),
    )
    return path, summary
