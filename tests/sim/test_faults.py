"""The fault library: each kind injects exactly the equation its docstring states."""

from __future__ import annotations

import numpy as np
import pytest

from gateway.bus.codec import FrameCodec
from gateway.errors import ConfigError
from gateway.model.plant import ActuatorPlant
from gateway.model.system import SystemConfig
from gateway.sim.scenario import FaultSpec, Scenario, generate
from gateway.sim.simulate import simulate
from gateway.synthesis.design import FilterDesign
from sim_ecus.nodes import EcuNode, FccNode, ecu_for

DT = 1e-3


def _signals(system: SystemConfig, fault: FaultSpec, duration: float = 1.0, runs: int = 2):  # type: ignore[no-untyped-def]
    bounds = {j: m.disturbance_bound for j, m in system.models.items()}
    scenario = Scenario("f", duration=duration, faults=(fault,))
    return generate(scenario, system.agent_ids, DT, bounds, list(range(runs)))


def test_oscillation_is_a_sinusoid_from_the_onset() -> None:
    t = np.arange(0, 2, 1e-3)
    spec = FaultSpec(1, "oscillation", onset=0.5, size=0.2, frequency_hz=3.0, end=1.5)
    expected = np.where((t >= 0.5) & (t < 1.5), 0.2 * np.sin(2 * np.pi * 3.0 * (t - 0.5)), 0.0)
    np.testing.assert_allclose(spec.signal(t), expected, atol=0, rtol=0)


def test_loss_of_effectiveness_is_minus_the_lost_fraction_of_the_command(
    system: SystemConfig,
) -> None:
    spec = FaultSpec(2, "loss_of_effectiveness", onset=0.4, size=0.3)
    s = _signals(system, spec)
    c = s.column(2)
    g = 1.0 - 0.3
    on = s.t >= 0.4
    # u + f = g u after the onset (the applied command), u before.
    np.testing.assert_allclose((s.u + s.f)[on, :, c], g * s.u[on, :, c], rtol=1e-12)
    np.testing.assert_array_equal(s.f[~on, :, c], 0.0)
    assert not np.any(s.f[:, :, [k for k in range(3) if k != c]])
    with pytest.raises(ConfigError, match=r"\(0, 1\]"):
        FaultSpec(2, "loss_of_effectiveness", onset=0.4, size=1.5)


def test_jam_holds_the_position_from_the_onset(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    spec = FaultSpec(1, "jam", onset=0.3, size=1.0, end=0.7)
    s = _signals(system, spec)
    c = s.column(1)
    assert not np.any(s.f)
    np.testing.assert_array_equal(s.jam[:, 0, c], (s.t >= 0.3) & (s.t < 0.7))
    # The plant itself: x[k+1] = x[k] while jammed.
    plant = ActuatorPlant(system.models[1], DT, runs=s.runs)
    y = np.array(
        [
            plant.step(s.u[k, :, c], s.d[k, :, c], s.f[k, :, c], s.jam[k, :, c])
            for k in range(s.cycles)
        ]
    )
    k0, k1 = round(0.3 / DT), round(0.7 / DT)
    # y[k] samples x[k]; x stops changing from k0 on: y[k0..k1] all equal y[k0].
    np.testing.assert_array_equal(y[k0 : k1 + 1], np.broadcast_to(y[k0], y[k0 : k1 + 1].shape))
    assert not np.allclose(y[k1 + 5], y[k0])  # moves again once released
    # The offline simulation carries the held position to the bus.
    positions = simulate(system, designs, s).positions[:, :, c]
    np.testing.assert_array_equal(
        positions[k0 : k1 + 1], np.broadcast_to(positions[k0], (k1 + 1 - k0, s.runs))
    )


def test_sensor_bias_moves_the_measurement_not_the_plant(
    system: SystemConfig, designs: dict[int, FilterDesign]
) -> None:
    bias = 5e-9
    spec = FaultSpec(3, "sensor_bias", onset=0.5, size=bias)
    faulty = _signals(system, spec)
    healthy = _signals(system, FaultSpec(3, "step", onset=0.5, size=0.0))
    c = faulty.column(3)
    assert not np.any(faulty.f)
    a = simulate(system, designs, faulty).positions
    b = simulate(system, designs, healthy).positions
    lsb = system.models[3].position_resolution
    on = faulty.t >= 0.5
    # y_bus - y_plant = b, to the quantisation (both runs quantise the same plant output).
    np.testing.assert_allclose(a[on, :, c] - b[on, :, c], bias, atol=lsb)
    np.testing.assert_array_equal(a[~on], b[~on])
    np.testing.assert_array_equal(np.delete(a, c, axis=2), np.delete(b, c, axis=2))


def test_ecu_node_applies_jam_and_sensor_bias_like_the_simulation(system: SystemConfig) -> None:
    codec = FrameCodec(agents=system.agent_ids)
    for spec in (
        FaultSpec(1, "jam", onset=0.2, size=1.0),
        FaultSpec(1, "sensor_bias", onset=0.2, size=1e-9),
    ):
        s = _signals(system, spec, duration=0.4, runs=1)
        c = s.column(1)
        fcc = FccNode(codec, system.agent_ids, s.u[:, 0, :])
        node = EcuNode(
            codec,
            system.models[1],
            DT,
            s.d[:, 0, c],
            s.f[:, 0, c],
            jam=s.jam[:, 0, c],
            sensor=s.sensor[:, 0, c],
        )
        reference = ActuatorPlant(system.models[1], DT, runs=1)
        for k in range(s.cycles):
            frame = codec.decode(fcc.command(k))
            (msg,) = node.on_command(frame)  # type: ignore[arg-type]
            u_bus = np.array([frame.commands[1]])  # type: ignore[union-attr]
            y = reference.step(
                u_bus, s.d[k : k + 1, 0, c], s.f[k : k + 1, 0, c], s.jam[k : k + 1, 0, c]
            )
            y_bus, _ = reference.quantise(y + s.sensor[k : k + 1, 0, c])
            decoded = codec.decode(msg)
            assert decoded.position == pytest.approx(
                float(y_bus[0]), abs=system.models[1].position_resolution
            )  # type: ignore[union-attr]


def test_ecu_loses_effectiveness_on_the_command_it_received(system: SystemConfig) -> None:
    """u_applied = (1 - b) u_bus: the 13-bit command off the bus, not the scenario's u."""
    codec = FrameCodec(agents=system.agent_ids)
    b = 0.3
    s = _signals(system, FaultSpec(2, "loss_of_effectiveness", onset=0.2, size=b), 0.4, runs=1)
    c = s.column(2)
    np.testing.assert_array_equal(s.loss[:, 0, c], np.where(s.t >= 0.2, b, 0.0))
    np.testing.assert_array_equal(s.additive_without_loss(), 0.0)
    fcc = FccNode(codec, system.agent_ids, s.u[:, 0, :])
    node = ecu_for(codec, system.models[2], DT, s)
    reference = ActuatorPlant(system.models[2], DT, runs=1)
    scenario_u = ActuatorPlant(system.models[2], DT, runs=1)  # what the ECU used to do
    for k in range(s.cycles):
        frame = codec.decode(fcc.command(k))
        node.on_command(frame)  # type: ignore[arg-type]
        u_bus = np.array([frame.commands[2]])  # type: ignore[union-attr]
        g = 1.0 - s.loss[k, 0, c]
        reference.step(g * u_bus, s.d[k : k + 1, 0, c], np.zeros(1))
        scenario_u.step(u_bus, s.d[k : k + 1, 0, c], s.f[k : k + 1, 0, c])
    x = np.asarray(node.plant.x)  # the ECU's plant: one run, in Python floats
    np.testing.assert_allclose(x, reference.x[0], rtol=1e-12, atol=0)
    # The two models differ by b (u - u_bus): small, but not within rounding.
    assert np.max(np.abs(x - scenario_u.x[0])) > 1e3 * np.max(np.abs(x - reference.x[0]))


def test_fault_kind_and_frequency_are_checked() -> None:
    with pytest.raises(ConfigError, match="oscillation"):
        FaultSpec(1, "wobble", 1.0, 0.1)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="frequency_hz"):
        FaultSpec(1, "oscillation", 1.0, 0.1, frequency_hz=0.0)
