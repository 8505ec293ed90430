"""The layout of a run's recordings, read back from the files with Rerun's own reader.

Every gateway's file of a run carries the same blueprint, with every gateway's views (so
``rerun <run>/*.rrd`` shows them all, whichever file the viewer takes its layout from), and
each view shows exactly the entities it is meant to: the residuals view its residuals and
thresholds and nothing else, the verdict timeline its agents' named states, and so on.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rrd_layout import (
    chunk_counts,
    entities,
    series,
    shown,
    state_changes,
    text_lines,
    time_axes,
    views,
)

from gateway.fdi.thresholds import Thresholds
from gateway.model.system import SystemConfig
from gateway.runtime.rig import build_and_run, scenario_signals
from gateway.sim.scenario import FaultSpec, Scenario
from gateway.store.recording import record_scenario, record_simulation
from gateway.synthesis.design import FilterDesign

SCENARIO = Scenario(
    "layout",
    duration=3.0,
    seed=31,
    faults=(FaultSpec(agent=1, kind="step", onset=2.0, size=0.3),),
)
GATEWAYS = (1, 2, 3)
TIMING = ("sync_to_position", "deadline", "fault_to_status")


def expected_live_views(members: dict[int, tuple[int, ...]]) -> dict[str, tuple[str, set[str]]]:
    """Per view title: its class and the entities it must show, for the live layout."""
    out: dict[str, tuple[str, set[str]]] = {}
    for i, agents in members.items():
        base, timing = f"/agent_{i}", f"/timing/agent_{i}"
        out[f"Gateway {i}: residuals vs thresholds"] = (
            "TimeSeries",
            {f"{base}/residual", f"{base}/threshold_upper", f"{base}/threshold_lower"},
        )
        out[f"Gateway {i}: verdicts"] = (
            "StateTimeline",
            {f"{base}/verdict/agent_{j}" for j in agents},
        )
        out[f"Gateway {i}: commands and positions received"] = (
            "TimeSeries",
            {f"{base}/commands", f"{base}/positions"},
        )
        out[f"Gateway {i}: frame health (received, missing, late, invalid)"] = (
            "TimeSeries",
            {f"{base}/health/command", f"{base}/bad_frames"}
            | {f"{base}/health/agent_{j}" for j in agents},
        )
        out[f"Gateway {i}: timing (ms)"] = (
            "TimeSeries",
            {f"{timing}/sync_period"}
            | {f"{timing}/{what}/agent_{j}" for j in agents for what in TIMING},
        )
    out["Verdict changes"] = ("TextLog", {f"/events/gateway_{i}" for i in members})
    return out


def test_every_gateway_file_of_a_run_has_the_whole_runs_views_each_showing_its_entities(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
    tmp_path: Path,
) -> None:
    build_and_run(
        system,
        designs,
        thresholds,
        SCENARIO,
        record_dir=tmp_path,
        recording_id="layout",
        channel=f"layout-{threading.get_ident()}",
    )
    files = [tmp_path / f"gateway_{i}.rrd" for i in GATEWAYS]
    members = {i: designs[i].members for i in GATEWAYS}
    expected = expected_live_views(members)
    logged = set().union(*(entities(f) for f in files))
    for f in files:
        layout = views(f)
        assert set(layout) == set(expected), f.name
        for name, (kind, query) in layout.items():
            want_kind, want = expected[name]
            assert kind == want_kind, name
            assert shown(query, logged) == want, name
        # The whole run on every plot's time axis: an infinite range of its own (not linked
        # to the global axis, which follows the time cursor in a window of ~1,500 cycles).
        axes = time_axes(f)
        plots = {n for n, (kind, _) in layout.items() if kind in ("TimeSeries", "StateTimeline")}
        assert set(axes) == plots, f.name
        for name, axis in axes.items():
            assert axis["view_range"] == [{"start": None, "end": None}], name
            assert "link" not in axis, name
        # Closed, the file is rewritten in large chunks (the viewer fetches a file's chunks
        # around its time cursor): 3,000 cycles pushed once a second are one chunk an entity.
        counts = chunk_counts(f)
        assert counts[f"/agent_{f.stem[-1]}/residual"] == 1, counts
    # The commands each gateway took from the SYNC, per agent: the same in every gateway, on
    # every cycle of the run (no SYNC was lost), and moving (the scenario's commands).
    sent = scenario_signals(system, SCENARIO).u[:, 0, :]
    taken = {
        i: dict(series(tmp_path / f"gateway_{i}.rrd", f"/agent_{i}/commands")) for i in GATEWAYS
    }
    assert all(len(t) == 3000 for t in taken.values()), {i: len(t) for i, t in taken.items()}
    for j in (1, 2, 3):
        per_gateway = {
            i: [taken[i][k][members[i].index(j)] for k in sorted(taken[i])] for i in GATEWAYS
        }
        assert per_gateway[1] == per_gateway[2] == per_gateway[3], j
        # The FCC's commands, to the resolution of their DBC signal.
        np.testing.assert_allclose(per_gateway[1], sent[: len(per_gateway[1]), j - 1], atol=5e-4)
        assert np.ptp(per_gateway[1]) > 0.01, j
    # The verdict timelines hold named states: gateway 1 sees agent 1's step at 2 s (cycle
    # 2000) and raises it within the persistence, agent 2 stays OK after the warm-up.
    changes = state_changes(files[0], "/agent_1/verdict/agent_1")
    assert changes[0][1] in ("NOT_READY", "OK")
    faults = [c for c, s in changes if s == "FAULT"]
    assert faults and 2000 <= faults[0] <= 2010, changes
    assert [s for _, s in state_changes(files[0], "/agent_1/verdict/agent_2")][-1] == "OK"


def test_a_sequential_runs_files_show_the_statistic_against_its_limit(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    cusum_thresholds: Thresholds,
    tmp_path: Path,
) -> None:
    """Gateways that decide by the CUSUM bank: one more view per gateway, its statistic and
    limit and nothing else; the statistic is 0 while not judged and crosses the limit where
    the verdict goes FAULT."""
    build_and_run(
        system,
        designs,
        cusum_thresholds,
        SCENARIO,
        record_dir=tmp_path,
        recording_id="layout-cusum",
        channel=f"layout-cusum-{threading.get_ident()}",
    )
    files = [tmp_path / f"gateway_{i}.rrd" for i in GATEWAYS]
    members = {i: designs[i].members for i in GATEWAYS}
    expected = expected_live_views(members)
    for i in GATEWAYS:
        expected[f"Gateway {i}: CUSUM statistic vs limit"] = (
            "TimeSeries",
            {f"/agent_{i}/cusum", f"/agent_{i}/cusum_limit"},
        )
    logged = set().union(*(entities(f) for f in files))
    for f in files:
        layout = views(f)
        assert set(layout) == set(expected), f.name
        for name, (kind, query) in layout.items():
            assert (kind, shown(query, logged)) == expected[name], name
    statistic = dict(series(files[0], "/agent_1/cusum"))
    limit = cusum_thresholds.gateways[1].cusum
    assert limit is not None and len(statistic) == 3000
    fault = next(c for c, s in state_changes(files[0], "/agent_1/verdict/agent_1") if s == "FAULT")
    # Not judged before the warm-up's end (NOT_READY): 0. Over the limit where it is FAULT.
    assert all(statistic[k][0] == 0.0 for k in range(100))
    assert max(statistic[k][0] for k in range(1000, 2000)) < limit.limit[0]
    assert statistic[fault][0] > limit.limit[0] and 2000 <= fault <= 2100, fault
    recorded_limit = dict(series(files[0], "/agent_1/cusum_limit"))
    assert all(row == pytest.approx(limit.limit.tolist()) for row in recorded_limit.values())


def test_the_simulation_recording_has_the_offline_views_each_showing_its_entities(
    tmp_path: Path,
) -> None:
    cycles = 200
    t = np.arange(cycles) * 1e-3
    members = {1: (1, 2, 3), 2: (1, 2), 3: (2, 3)}
    alarms = {i: np.zeros((cycles, len(m))) for i, m in members.items()}
    alarms[1][120:, 0] = 1.0  # gateway 1 raises agent 1 at cycle 120
    path = tmp_path / "simulate.rrd"
    record_simulation(
        path,
        "sim",
        t,
        np.zeros((cycles, 3)),
        np.zeros((cycles, 3)),
        {i: np.zeros((cycles, len(m))) for i, m in members.items()},
        members,
        {i: np.ones(len(m)) for i, m in members.items()},
        {i: -np.ones(len(m)) for i, m in members.items()},
        alarms,
        scenario_faults=(
            FaultSpec(agent=1, kind="step", onset=0.12, size=0.3),
            FaultSpec(agent=2, kind="jam", onset=0.05, size=0.0, end=0.15),
        ),
    )
    logged = entities(path)
    expected = {
        **{
            f"Gateway {i}: residuals vs thresholds": (
                "TimeSeries",
                {f"/agent_{i}/{e}" for e in ("residual", "threshold_upper", "threshold_lower")},
            )
            for i in members
        },
        **{
            f"Gateway {i}: verdicts": (
                "StateTimeline",
                {f"/agent_{i}/verdict/agent_{j}" for j in m}
                | {f"/scenario/agent_{j}" for j in m if j in (1, 2)},  # the faulty agents
            )
            for i, m in members.items()
        },
        "Positions": ("TimeSeries", {"/positions"}),
        "Injected faults": ("TimeSeries", {"/faults"}),
        "Verdict changes": (
            "TextLog",
            {f"/events/gateway_{i}" for i in members} | {"/events/scenario"},
        ),
    }
    layout = views(path)
    assert set(layout) == set(expected)
    for name, (kind, query) in layout.items():
        assert (kind, shown(query, logged)) == expected[name], name
    assert state_changes(path, "/agent_1/verdict/agent_1") == [(0, "OK"), (120, "FAULT")]
    assert state_changes(path, "/agent_3/verdict/agent_3") == [(0, "OK")]
    # When each fault is injected, a timeline per faulty agent above the verdicts.
    assert state_changes(path, "/scenario/agent_1") == [
        (0, "no fault injected"),
        (120, "step 0.3 injected"),
    ]
    assert state_changes(path, "/scenario/agent_2") == [
        (0, "no fault injected"),
        (50, "jam 0 injected"),
        (150, "no fault injected"),
    ]
    assert text_lines(path, "/events/scenario") == [
        (50, "scenario: agent 2 jam 0 begins"),
        (120, "scenario: agent 1 step 0.3 begins"),
        (150, "scenario: agent 2 jam 0 ends"),
    ]
    assert text_lines(path, "/events/gateway_1") == [
        (0, "gateway 1: agent 1 - -> OK"),
        (0, "gateway 1: agent 2 - -> OK"),
        (0, "gateway 1: agent 3 - -> OK"),
        (120, "gateway 1: agent 1 OK -> FAULT"),
    ]


def test_a_live_runs_scenario_file_marks_its_fault_onsets_in_the_runs_layout(
    tmp_path: Path,
) -> None:
    members = {1: (1, 2, 3), 2: (1, 2, 3), 3: (1, 2, 3)}
    faults = (FaultSpec(agent=3, kind="ramp", onset=35.0, size=0.3),)
    path = record_scenario(tmp_path / "scenario.rrd", "run", members, faults, 0.001)
    assert text_lines(path, "/events/scenario") == [(35_000, "scenario: agent 3 ramp 0.3 begins")]
    assert set(views(path)) == set(expected_live_views(members))  # the gateways' layout


@pytest.mark.parametrize(
    ("query", "want"),
    [
        (("/a/x",), {"/a/x"}),
        (("/a/**",), {"/a", "/a/x", "/a/x/y"}),
        (("+ /a/**\n- /a/x/**",), {"/a"}),
    ],
)
def test_the_query_reading_of_the_helper(query: tuple[str, ...], want: set[str]) -> None:
    assert shown(query, {"/a", "/a/x", "/a/x/y", "/b"}) == want


def test_a_connected_viewer_gets_the_recording_10_times_a_second(
    system: SystemConfig,
    designs: dict[int, FilterDesign],
    thresholds: Thresholds,
) -> None:
    """``--connect``: a Rerun relay in this process, bound to 127.0.0.1, stands in for the
    viewer. Over 2 s of bus time every gateway pushes at least 20 times (every 0.1 s), and
    the relay takes every push within the 10 ms a push may wait."""
    stand_in = rr.RecordingStream("viewer-stand-in")
    url = rr.serve_relay(bind_ip="127.0.0.1", grpc_port=0, recording=stand_in)
    try:
        run = build_and_run(
            system,
            designs,
            thresholds,
            Scenario("connect", duration=2.0, seed=5, faults=()),
            connect=url,
            channel=f"connect-{threading.get_ident()}",
        )
    finally:
        stand_in.disconnect()
    for i, gateway in run.gateways.items():
        recorder = gateway.recorder
        assert recorder is not None and recorder.path is None  # the viewer only: no file
        assert recorder.pushes >= 20, (i, recorder.pushes)
        assert recorder.viewer_behind == 0, (i, recorder.viewer_behind)
