"""The campaign's confusion matrices per fault kind and size, on hand-made unit results."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from gateway.campaign.load import campaign_from_mapping
from gateway.campaign.report import figures, markdown, pooled_percent, summarise
from gateway.campaign.run import CampaignRun
from gateway.campaign.spec import Campaign

AGENTS = (1, 2, 3)
SEEDS = 4

CAMPAIGN: dict[str, Any] = {
    "name": "sizes",
    "system": "paper",
    "duration": 1.5,
    "onset": 0.8,
    "warmup": 0.3,
    "seeds": {
        "faults": {"first": 1, "count": SEEDS},
        "calibration": {"first": 1000, "count": 2},
        "validation": {"first": 5000, "count": 2},
    },
    "methods": ["discrete", "bit"],
    "agents": [1, 3],
    "faults": [
        {"kind": "step", "sizes": [0.003, 0.1]},
        {"kind": "jam", "sizes": [1]},
    ],
}


def _result(agent: int, kind: str, size: float, blamed: dict[str, list[int]]) -> dict[str, Any]:
    """One fault unit's result as run_unit writes it: every seed blames ``blamed[method]``."""
    runs = {
        m: [
            {
                "detected_at": 1.0 if agent in b else None,
                "delay": 0.2 if agent in b else None,
                "blamed": b,
            }
            for _ in range(SEEDS)
        ]
        for m, b in blamed.items()
    }
    return {
        "unit": {"kind": "fault", "fault": [agent, kind, 0.8, size, 1.0, None, 1.0]},
        "label": f"{kind} {size:g} on agent {agent}",
        "family_size": size,
        "methods": {m: {"runs": r, "before_onset": [0] * SEEDS} for m, r in runs.items()},
    }


def _run() -> tuple[Campaign, CampaignRun]:
    """The 0.003 step is never detected; the 0.1 step and the jam are always isolated by
    ``discrete``; ``bit`` blames agent 2 as well on the jam of agent 1."""
    results = []
    for j in (1, 3):
        results.append(_result(j, "step", 0.003, {"discrete": [], "bit": []}))
        results.append(_result(j, "step", 0.1, {"discrete": [j], "bit": [j]}))
        results.append(_result(j, "jam", 1, {"discrete": [j], "bit": [j] if j == 3 else [1, 2]}))
    campaign = campaign_from_mapping(CAMPAIGN)
    calibration = {"methods": {m: {} for m in campaign.methods}}
    return campaign, CampaignRun(calibration=calibration, results=results)


def test_per_size_matrices_keep_the_undetectable_size_apart() -> None:
    campaign, run = _run()
    summary = summarise(campaign, AGENTS, run)
    summary = json.loads(json.dumps(summary))  # as summary.json holds it
    discrete = summary["methods"]["discrete"]
    by_size = discrete["confusion_by_size"]
    assert list(by_size) == ["step 0.003 [cmd]", "step 0.1 [cmd]", "jam 1 [no size]"]
    small, large = by_size["step 0.003 [cmd]"], by_size["step 0.1 [cmd]"]
    assert (small["kind"], small["size"], small["unit"]) == ("step", 0.003, "cmd")
    assert small["runs"] == large["runs"] == {"1": SEEDS, "3": SEEDS}
    # The small size: every run of either faulty agent in `none`; the large: on the diagonal.
    for j in ("1", "3"):
        assert small["confusion"][j] == {"1": 0, "2": 0, "3": 0, "none": SEEDS}
        assert large["confusion"][j] == {"1": 0, "2": 0, "3": 0, "none": 0} | {j: SEEDS}
    # The pooled matrix is unchanged: it mixes the three cells.
    assert discrete["confusion"]["1"] == {"1": 2 * SEEDS, "2": 0, "3": 0, "none": SEEDS}
    jam = summary["methods"]["bit"]["confusion_by_size"]["jam 1 [no size]"]
    assert jam["confusion"]["1"] == {"1": SEEDS, "2": SEEDS, "3": 0, "none": 0}


def test_per_size_report_section_and_figures(tmp_path: Path) -> None:
    campaign, run = _run()
    summary = summarise(campaign, AGENTS, run)
    paths = figures(campaign, summary, AGENTS, tmp_path, {})
    per_size = [p.name for p in paths if p.name.startswith("confusion_by_size_")]
    assert per_size == ["confusion_by_size_discrete.png", "confusion_by_size_bit.png"]
    assert all((tmp_path / name).stat().st_size > 1000 for name in per_size)
    text = markdown(campaign, summary, AGENTS, [], paths)
    pooled = text.index("## Isolation: confusion matrices (all fault kinds and sizes)")
    section = text.index("## Isolation per fault kind and size")
    assert pooled < section < text.index("## Figures")
    header = "| method | faulty | runs | agent 1 | agent 2 | agent 3 | none |"
    small = text.index("### step 0.003 [cmd]")
    large = text.index("### step 0.1 [cmd]")
    jam = text.index("### jam 1 [no size]")
    assert section < small < large < jam
    assert header in text[small:large]
    assert "| discrete | agent 1 | 4 | 0 % | 0 % | 0 % | 100 % |" in text[small:large]
    assert "| discrete | agent 3 | 4 | 0 % | 0 % | 100 % | 0 % |" in text[large:jam]
    # bit blames agents 1 and 2 on every run of agent 1's jam: 100 % in both columns.
    assert "| bit | agent 1 | 4 | 100 % | 100 % | 0 % | 0 % |" in text[jam:]
    assert "![confusion_by_size_bit](confusion_by_size_bit.png)" in text


def test_pooled_matrix_is_in_percent_of_runs_not_of_blames() -> None:
    """bit blames agents 1 and 2 on agent 1's jam: 16 blames in 12 runs of agent 1."""
    campaign, run = _run()
    bit = summarise(campaign, AGENTS, run)["methods"]["bit"]
    assert bit["confusion"]["1"] == {"1": 2 * SEEDS, "2": SEEDS, "3": 0, "none": SEEDS}
    assert bit["confusion_runs"] == {"1": 3 * SEEDS, "3": 3 * SEEDS}
    agent1, agent2, agent3 = pooled_percent(bit, AGENTS)
    assert agent1 == pytest.approx([200 / 3, 100 / 3, 0, 100 / 3])
    assert all(math.isnan(p) for p in agent2)  # agent 2 was never faulty
    assert agent3 == pytest.approx([0, 0, 200 / 3, 100 / 3])
