"""The evaluation campaign: parsing, resume, the Dask path and the CLI."""

from __future__ import annotations

import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gateway.campaign import baselines
from gateway.campaign.baselines import Bands
from gateway.campaign.fa_target import allowed_alarms
from gateway.campaign.load import campaign_from_mapping, load_campaign, resolve_system
from gateway.campaign.report import write_report
from gateway.campaign.run import (
    UnitContext,
    _merge_calibration,
    _reference,
    detectors,
    run_campaign,
    run_unit,
)
from gateway.campaign.spec import Campaign, Unit, calibration_unit, calibration_units, work_units
from gateway.cli import main
from gateway.errors import ConfigError
from gateway.fdi.sequential import CusumSettings
from gateway.model.system import SystemConfig
from gateway.store.artifacts import save_designs
from gateway.synthesis.design import FilterDesign

REPO = Path(__file__).resolve().parents[2]

TINY: dict[str, Any] = {
    "name": "tiny",
    "system": "paper",
    "duration": 1.5,
    "onset": 0.8,
    "warmup": 0.3,
    "seeds": {
        "faults": {"first": 1, "count": 2},
        "calibration": {"first": 1000, "count": 2},
        "validation": {"first": 5000, "count": 2},
    },
    "methods": ["discrete", "bit", "kalman", "cusum"],
    "agents": [1, 3],
    "faults": [
        {"kind": "step", "sizes": [0.1]},
        {"kind": "jam", "sizes": [1]},
    ],
}


def _tiny() -> Campaign:
    return campaign_from_mapping(TINY)


def _prepared(tmp: Path, system: SystemConfig, designs: dict[int, FilterDesign]) -> Path:
    """An output directory holding the session's design (so no test redesigns)."""
    tmp.mkdir(parents=True, exist_ok=True)
    save_designs(tmp / "design_discrete.json", designs, system)
    return tmp


def test_shipped_campaigns_parse_and_meet_the_grid(system: SystemConfig) -> None:
    for name in ("three", "six"):
        c = load_campaign(REPO / "campaigns" / f"{name}.yaml")
        sized = [f for f in c.faults if len(f.sizes) >= 4]
        assert len(sized) >= 5 and c.fault_seeds.count >= 20
        assert {"discrete", "paper", "bit", "kalman"} <= set(c.methods)
    three = load_campaign(REPO / "campaigns" / "three.yaml")
    assert resolve_system(three, REPO / "campaigns" / "three.yaml").name == "paper.yaml"
    units = work_units(three, system)
    assert len([u for u in units if u.kind == "fault"]) == 21 * 3


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"duration": None}, "missing required field 'duration'"),
        ({"faults": [{"kind": "spike", "sizes": [1]}]}, r"faults\[0\]\.kind: expected one of"),
        ({"faults": [{"kind": "step", "sizes": []}]}, "non-empty list"),
        ({"methods": ["discrete", "svm"]}, "methods: expected names out of"),
        ({"onset": 5.0}, "onset: expected warmup <= onset < duration"),
        ({"colour": "red"}, r"unknown fields \['colour'\]"),
        ({"disturbance": "pink"}, r"disturbance: expected one of \['clipped', 'gaussian'\]"),
        (
            {"seeds": {**TINY["seeds"], "validation": {"first": 1001, "count": 2}}},
            r"seeds not used by the calibration, got \[1001\]",
        ),
    ],
)
def test_bad_campaigns_say_what_was_expected(change: dict[str, Any], message: str) -> None:
    data = {**TINY, **change}
    data = {k: v for k, v in data.items() if v is not None}
    with pytest.raises(ConfigError, match=message):
        campaign_from_mapping(data)


def test_every_unit_of_a_gaussian_campaign_draws_unclipped_disturbances(
    system: SystemConfig,
) -> None:
    campaign = campaign_from_mapping({**TINY, "disturbance": "gaussian"})
    units = [calibration_unit(campaign), *work_units(campaign, system)]
    assert {u.scenario().admissible.disturbance_clipped for u in units} == {False}
    assert {u.scenario().admissible.disturbance_clipped for u in work_units(_tiny(), system)} == {
        True
    }
    # The digest tells the two apart: a resumed campaign never mixes them.
    assert units[1].digest("x") != work_units(_tiny(), system)[0].digest("x")


def test_unknown_system_is_refused(tmp_path: Path) -> None:
    c = campaign_from_mapping({**TINY, "system": "nine"})
    with pytest.raises(ConfigError, match="expected a preset name"):
        resolve_system(c, tmp_path / "c.yaml")


def test_interrupted_campaign_resumes_without_redoing_units(
    tmp_path: Path, system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    campaign = _tiny()
    out = _prepared(tmp_path / "out", system, designs)
    total = len(calibration_units(campaign)) + len(work_units(campaign, system))
    with ProcessPoolExecutor(max_workers=2) as pool:
        first = run_campaign(campaign, system, out, pool, limit=2)
        assert (first.executed, first.reused, first.complete) == (2, 0, False)
        assert len(list((out / "units").glob("*.json"))) == 2
        second = run_campaign(campaign, system, out, pool)
        assert (second.executed, second.reused, second.complete) == (total - 2, 2, True)
        # Losing one unit's file redoes that unit only.
        victim = sorted((out / "units").glob("*.json"))[-1]
        victim.unlink()
        third = run_campaign(campaign, system, out, pool)
        assert (third.executed, third.reused) == (1, total - 1)
    assert third.results == second.results
    report, summary = write_report(campaign, system.agent_ids, third, out)
    text = report.read_text(encoding="utf-8")
    assert "## Main table" in text and "| kalman | jam |" in text
    for png in (
        "detection_vs_size.png",
        "delays.png",
        "confusion.png",
        "confusion_by_size_bit.png",
    ):
        assert (out / png).stat().st_size > 1000
    # A 0.1 step and a jam are found by the deployed filter on every run.
    assert summary["methods"]["discrete"]["kinds"]["step"]["sizes"]["0.1"]["detection_rate"] == 1
    assert summary["methods"]["discrete"]["kinds"]["jam"]["all"]["detection_rate"] == 1
    assert calibration_unit(campaign).kind == "calibration"
    assert summary["methods"]["cusum"]["kinds"]["step"]["sizes"]["0.1"]["detection_rate"] == 1
    assert "lorden" not in summary  # the sup/inf rule sets no false-alarm rate to bound by


def test_a_targeted_campaign_rates_every_method_against_lordens_bound(
    tmp_path: Path, system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    data = {
        **{k: v for k, v in TINY.items() if k != "margin"},
        "false_alarm_target": 1.0,
        "faults": [{"kind": "step", "sizes": [0.03, 0.1]}, {"kind": "jam", "sizes": [1]}],
    }
    campaign = campaign_from_mapping(data)
    out = _prepared(tmp_path / "out", system, designs)
    with ProcessPoolExecutor(max_workers=2) as pool:
        run = run_campaign(campaign, system, out, pool)
    report, summary = write_report(campaign, system.agent_ids, run, out)
    lorden = summary["lorden"]
    assert lorden["arl_cycles"] == pytest.approx(3 * 3600 / system.frame_period)
    for size in ("0.03", "0.1"):
        for j in ("1", "3"):  # the agents with fault runs
            cell = summary["methods"]["cusum"]["kinds"]["step"]["sizes"][size]["agents"][j]
            steady = lorden["steady"][size][j]
            matched = lorden["signature"]["step"][size][j]
            assert steady > 0 and matched > 0
            ratios = lorden["ratios"]
            assert ratios["steady"]["cusum"][size][j] == pytest.approx(cell["mean_delay"] / steady)
            assert ratios["signature"]["cusum"]["step"][size][j] == pytest.approx(
                cell["mean_delay"] / matched
            )
        # Agent 2 has bounds but no fault runs: no ratio.
        assert lorden["ratios"]["steady"]["cusum"][size]["2"] is None
    # A shift 10/3 times larger: (3/10)² of the steady bound.
    for j in ("1", "2", "3"):
        assert lorden["steady"]["0.1"][j] == pytest.approx(
            lorden["steady"]["0.03"][j] * 0.09, rel=1e-9
        )
    # A jam depends on the commands: no signature bound.
    assert set(lorden["signature"]) == {"step"}
    text = report.read_text(encoding="utf-8")
    assert "## Delay against Lorden's bound" in text
    # The level swept: one point per target, its validated false alarms from the validation
    # units, and a detection rate that cannot fall as the target (and so the bands) loosens.
    for m, ms in summary["methods"].items():
        curves = ms["curves"]
        assert [p["ratio"] for p in curves] == list(run.ratios)
        assert curves[run.ratios.index(1.0)]["false_alarms"] == {
            k: v for k, v in ms["false_alarms"].items() if k != "per_agent"
        }
        rates = [p["kinds"]["step"]["0.03"]["detection_rate"] for p in curves]
        assert rates == sorted(rates), (m, rates)
    assert "## Detection against validated false alarms" in text and "### jam" in text
    for png in ("detection_vs_false_alarms.png", "delay_vs_false_alarms.png"):
        assert (out / png).stat().st_size > 1000
    assert "| cusum | step | 0.1 | 3 |" in text and "| discrete | step | 0.03 | 1 |" in text


def test_the_reference_is_kept_and_remade_when_its_inputs_change(
    tmp_path: Path,
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    campaign = _tiny()
    out = _prepared(tmp_path / "out", system, designs)
    said: list[str] = []
    filtered: list[int] = []  # runs of the deployed filter, once per batch of runs
    deployed = baselines._filter_residuals

    def counted(*args: Any) -> Any:
        filtered.append(1)
        return deployed(*args)

    monkeypatch.setattr(baselines, "_filter_residuals", counted)
    first = _reference(campaign, system, designs, None, out, said.append)
    with_cusum = len(filtered)
    again = _reference(campaign, system, designs, None, out, said.append)
    assert first.whitening is not None and again.whitening is not None
    assert len([s for s in said if "fitting the cusum whitening" in s]) == 1
    # Read back bit for bit: a resumed campaign's fingerprint, and so its units, are the same.
    for name in ("mean", "ar", "sigma"):
        assert np.array_equal(getattr(first.whitening, name), getattr(again.whitening, name))
    assert sorted(first.scales) == sorted(campaign.methods)
    for m, scale in first.scales.items():
        assert np.array_equal(scale.half, again.scales[m].half)
        assert np.array_equal(scale.centre, again.scales[m].centre)
        assert scale.one_sided == (m in ("kalman", "cusum")) and np.all(scale.half > 0)
    other = dataclasses.replace(campaign, cusum=CusumSettings(order=3))
    refit = _reference(other, system, designs, None, out, said.append)
    assert refit.whitening is not None and refit.whitening.order == 3
    assert len([s for s in said if "fitting the cusum whitening" in s]) == 2
    without = dataclasses.replace(campaign, methods=("discrete",))
    filtered.clear()
    plain = _reference(without, system, designs, None, out, said.append)
    assert plain.whitening is None and sorted(plain.scales) == ["discrete"]
    # The whitening and the cusum scale reuse the deployed residual the discrete scale needs.
    assert with_cusum == len(filtered) > 0


@pytest.fixture(scope="session")
def dask_offload() -> Any:
    """distributed's process-wide offload pool (thread ``Dask-Offload_0``), started once.

    It is a module-level executor that lives as long as the process, by distributed's design;
    starting it before a test keeps the leak check meaningful for everything else (the
    cluster's own threads and worker processes must still be gone after the test).
    """
    import asyncio

    import distributed  # in the test extra: missing is a failure, not a skip
    from distributed.utils import offload

    asyncio.run(offload(lambda: None))
    # Worker processes are spawned: multiprocessing's resource tracker (one helper process
    # per interpreter, by design) starts with the first; start it here for the same reason.
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    return distributed


def test_dask_local_cluster_gives_the_same_numbers(
    tmp_path: Path, system: SystemConfig, designs: dict[int, FilterDesign], dask_offload: Any
) -> None:
    distributed = dask_offload
    campaign = _tiny()
    local_out = _prepared(tmp_path / "local", system, designs)
    dask_out = _prepared(tmp_path / "dask", system, designs)
    with ProcessPoolExecutor(max_workers=2) as pool:
        local = run_campaign(campaign, system, local_out, pool)
    with (
        distributed.LocalCluster(
            n_workers=1,
            threads_per_worker=2,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        on_dask = run_campaign(campaign, system, dask_out, client.get_executor())
    assert on_dask.executed == local.executed
    _, a = write_report(campaign, system.agent_ids, local, local_out)
    _, b = write_report(campaign, system.agent_ids, on_dask, dask_out)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_evaluate_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--scheduler" in out and "resum" in out


def test_evaluate_bad_campaign_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nsystem: paper\nduration: 2\n", encoding="utf-8")
    assert main(["evaluate", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "missing required field 'onset'" in capsys.readouterr().err


def test_campaign_on_another_system_file(tmp_path: Path) -> None:
    """Nothing is three-agent specific: a two-agent system given by path next to the file."""
    import yaml

    from gateway.store.config import preset_path, read_yaml

    paper = read_yaml(preset_path("paper.yaml"))
    two = {**paper, "agents": paper["agents"][:2]}
    (tmp_path / "two.yaml").write_text(yaml.safe_dump(two), encoding="utf-8")
    data = {**TINY, "system": "two.yaml", "agents": None, "methods": ["discrete", "kalman"]}
    data = {k: v for k, v in data.items() if v is not None}
    campaign_file = tmp_path / "campaign.yaml"
    campaign_file.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = tmp_path / "out"
    assert main(["evaluate", str(campaign_file), "--out", str(out), "--workers", "1"]) == 0
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    confusion = summary["methods"]["discrete"]["confusion"]
    assert sorted(confusion) == ["1", "2"] and sorted(confusion["1"]) == ["1", "2", "none"]
    assert "| kalman | jam |" in (out / "report.md").read_text(encoding="utf-8")
    # Run again in a fresh interpreter: everything is reused, and the local path never
    # imports Dask.
    import subprocess
    import sys

    probe = (
        "import sys; from gateway.cli import main;"
        f" rc = main(['evaluate', {str(campaign_file)!r}, '--out', {str(out)!r}]);"
        " print(rc, sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    assert done.stdout.strip().splitlines()[-1] == "0 []"
    assert "0 units run" in done.stdout


def test_campaign_target_rule_holds_on_its_own_calibration_runs(
    tmp_path: Path, system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    data = {
        **{k: v for k, v in TINY.items() if k != "margin"},
        "duration": 4.0,
        "onset": 2.0,
        "false_alarm_target": 3000.0,  # per hour; 8 runs of 3.7 s: 8 alarms per agent
        "seeds": {**TINY["seeds"], "calibration": {"first": 1000, "count": 8}},
    }
    campaign = campaign_from_mapping(data)
    reference = _reference(campaign, system, designs, None, tmp_path, lambda _: None)
    ctx = UnitContext.for_campaign(campaign, system, designs, None, reference)
    assert "cusum" in ctx.methods
    units = calibration_units(campaign, chunk=3)  # three units: merged in seed order
    assert [len(u.seeds) for u in units] == [3, 3, 2]
    cal = _merge_calibration(campaign, ctx, [run_unit(u, ctx) for u in units])
    hours = 8 * (4.0 - campaign.warmup) / 3600
    assert allowed_alarms(3000.0, hours, agents=3) == 8
    bands = {}
    for det in detectors(ctx):
        entry = cal["methods"][det.name]
        assert entry["allowed"] == 8 and entry["hours"] == pytest.approx(hours)
        assert all(n <= 8 for n in entry["alarms_per_agent"])
        assert sum(entry["alarms_per_agent"]) == entry["alarms"]
        assert [p["ratio"] for p in entry["sweep"]] == list(ctx.ratios)
        assert [p["allowed"] for p in entry["sweep"]] == [
            allowed_alarms(3000.0 * r, hours, agents=3) for r in ctx.ratios
        ]
        bands[det.name] = tuple(
            Bands(np.array(p["upper"]), np.array(p["lower"])) for p in entry["sweep"]
        )
    # The same seeds through the validation path (alarm_states, rising edges) give the
    # calibration's own count, method by method, agent by agent, at every swept level.
    again = Unit("validation", calibration_unit(campaign).seeds, campaign.calibration.duration)
    val = run_unit(again, dataclasses.replace(ctx, bands=bands))
    for name, entry in cal["methods"].items():
        by_level = val["methods"][name]["false_alarms_by_level"]
        assert by_level == [p["alarms_per_agent"] for p in entry["sweep"]]
        assert val["methods"][name]["false_alarms"] == entry["alarms_per_agent"]
    # At such a high target every method does alarm (the bands are inside the sup/inf band).
    # At such a high target every method does alarm, inside its reference sup/inf band. (The
    # Kalman statistic of agent 2 sits at its peak on more than 8 separate stretches: no
    # level meets its share, and it raises none.)
    for entry in cal["methods"].values():
        assert entry["alarms"] > 0 and max(entry["level"]) <= 1 + 1e-8


def test_campaign_refuses_two_threshold_rules_and_a_bad_target() -> None:
    with pytest.raises(ConfigError, match="one threshold rule"):
        campaign_from_mapping({**TINY, "margin": 0.25, "false_alarm_target": 1.0})
    with pytest.raises(ConfigError, match="false_alarm_target: expected alarms per hour > 0"):
        campaign_from_mapping({**TINY, "false_alarm_target": 0})


def test_figures_are_written_when_no_method_detected_anything(
    tmp_path: Path, system: SystemConfig
) -> None:
    """No delays at all (every fault missed): the delay plot has nothing for a log axis."""
    from gateway.campaign.report import figures, summarise
    from gateway.campaign.run import CampaignRun

    campaign = _tiny()
    run = CampaignRun(calibration={"methods": {m: {} for m in campaign.methods}}, results=[])
    summary = summarise(campaign, system.agent_ids, run)
    paths = figures(campaign, summary, system.agent_ids, tmp_path, {})
    assert [p.name for p in paths] == [
        "detection_vs_size.png",
        "delays.png",
        "confusion.png",
        *[f"confusion_by_size_{m}.png" for m in campaign.methods],
    ]
    assert all(p.stat().st_size > 1000 for p in paths)
