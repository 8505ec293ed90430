"""Builders from datasheet parameters (gateway.model.actuators).

The expected matrices are typed in from Section 5 of the paper (and, for the datasheet sets,
worked out by hand from equations (3)-(11)), never taken from the builders' own output.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from gateway.errors import ConfigError
from gateway.model.actuators import (
    ActuatorParameters,
    EHAParameters,
    EHSAParameters,
    EMAParameters,
    build_eha,
    build_ehsa,
    build_ema,
    build_from_parameters,
    paper_parameters_eha,
    paper_parameters_ehsa,
    paper_parameters_ema,
    parameters_from_mapping,
)
from gateway.model.agents import AgentModel

RTOL = 1e-9

# --- Section 5, typed from the paper -------------------------------------------------------

PAPER_A1 = np.array(
    [
        [-130.7506, -38.9831, 0.0],
        [563.3803, -3.5211, -1.3204e10],
        [0.0, 0.0009, 0.0],
    ]
)
PAPER_B_U1 = np.array([[242.1307506], [0.0], [0.0]])
PAPER_B_D1 = np.array([[0.0], [-880.281690140845], [0.0]])
PAPER_C1 = np.array([[0.0, 0.0, 1.0]])

PAPER_A2 = np.array(
    [
        [0.0, 1.0, 0.0, 0.0],
        [-1.8182e6, -181.8182, 2.673e-5, 0.0],
        [0.0, -3.2e10, -598.6395, 5.8776e13],
        [0.0, 0.0, 0.0, -1000.0],
    ]
)
PAPER_B_U2 = np.array([[0.0], [0.0], [0.0], [3.04]])
PAPER_B_D2 = np.array([[0.0], [-0.018181818], [0.0], [0.0]])
PAPER_C2 = np.array([[1.0, 0.0, 0.0, 0.0]])

PAPER_A3 = np.array(
    [
        [-72.9167, -63.9881, 0.0, 0.0, 0.0],
        [0.0, -98.5510, 0.0, 0.0, -9.95e-5],
        [0.0, 0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, -1.8182e6, -181.8182, 2.67e-5],
        [0.0, 3464597.4010, 0.0, -3.2e15, -435.3741],
    ]
)
# Printed garbled as "[297.62456.630 0 0]"; the project's reading:
PAPER_B_U3 = np.array([[297.6245], [6.630], [0.0], [0.0], [0.0]])
PAPER_B_D3 = np.array([[0.0], [0.0], [0.0], [-0.0182], [0.0]])
PAPER_C3 = np.array([[0.0, 0.0, 1.0, 0.0, 0.0]])

Builder = Callable[..., AgentModel]

PAPER_CASES = [
    pytest.param(
        "EMA",
        build_ema,
        paper_parameters_ema,
        (PAPER_A1, PAPER_B_U1, PAPER_B_D1, PAPER_C1),
        id="EMA",
    ),
    pytest.param(
        "EHSA",
        build_ehsa,
        paper_parameters_ehsa,
        (PAPER_A2, PAPER_B_U2, PAPER_B_D2, PAPER_C2),
        id="EHSA",
    ),
    pytest.param(
        "EHA",
        build_eha,
        paper_parameters_eha,
        (PAPER_A3, PAPER_B_U3, PAPER_B_D3, PAPER_C3),
        id="EHA",
    ),
]

# --- plausible datasheet sets, with matrices worked out by hand ----------------------------

EMA_DATASHEET: dict[str, object] = {
    "L_EM": 2.5e-3,
    "R_EM": 0.8,
    "K_EM": 0.1,
    "K_m": 0.1,
    "J_EM": 5e-4,
    "B_EM": 1e-3,
    "r": 1e-3,
    "k_L": 2e6,
}
EMA_DATASHEET_A = np.array(
    [
        [-320.0, -40.0, 0.0],  # -R/L, -K_EM/L
        [200.0, -2.0, -4e6],  # K_m/J, -B/J, -r k_L/J
        [0.0, 1e-3, 0.0],
    ]
)
EMA_DATASHEET_B_U = np.array([[400.0], [0.0], [0.0]])
EMA_DATASHEET_B_D = np.array([[0.0], [-2000.0], [0.0]])

EHSA_DATASHEET: dict[str, object] = {
    "K_sv": 0.02,
    "omega_sv": 500.0,
    "K_Q": 1.5,
    "K_c": 1e-11,
    "A_H": 2e-3,
    "V_H": 2e-4,
    "beta_H": 8e8,
    "C_H": 1e-12,
    "m_H": 40.0,
    "B_H": 4000.0,
    "k_L": 4e7,
}
# 4 beta / V = 1.6e13 Pa/m^3
EHSA_DATASHEET_A = np.array(
    [
        [0.0, 1.0, 0.0, 0.0],
        [-1e6, -100.0, 5e-5, 0.0],
        [0.0, -3.2e10, -176.0, 2.4e13],
        [0.0, 0.0, 0.0, -500.0],
    ]
)
EHSA_DATASHEET_B_U = np.array([[0.0], [0.0], [0.0], [10.0]])
EHSA_DATASHEET_B_D = np.array([[0.0], [-0.025], [0.0], [0.0]])

EHA_DATASHEET: dict[str, object] = {  # paper structure: K_m = 0, direct path K_direct
    "L_EH": 2e-3,
    "R_EH": 0.4,
    "K_EH": 0.05,
    "K_m": 0.0,
    "J_m": 2e-4,
    "B_m": 2e-3,
    "D_p": 1.6e-6,
    "A_EH": 1.6e-3,
    "V_EH": 4e-4,
    "beta_EH": 8e8,
    "C_EH": 1e-12,
    "m_EH": 50.0,
    "B_EH": 5000.0,
    "k_L": 5e7,
    "K_direct": 0.01,
}
# 2 beta / V = 4e12 Pa/m^3
EHA_DATASHEET_A = np.array(
    [
        [-200.0, -25.0, 0.0, 0.0, 0.0],
        [0.0, -10.0, 0.0, 0.0, -8e-3],
        [0.0, 0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, -1e6, -100.0, 3.2e-5],
        [0.0, 6.4e6, 0.0, -6.4e9, -4.0],
    ]
)
EHA_DATASHEET_B_U = np.array([[500.0], [50.0], [0.0], [0.0], [0.0]])
EHA_DATASHEET_B_D = np.array([[0.0], [0.0], [0.0], [-0.02], [0.0]])

DATASHEET_CASES = [
    pytest.param(
        "EMA",
        EMA_DATASHEET,
        (EMA_DATASHEET_A, EMA_DATASHEET_B_U, EMA_DATASHEET_B_D),
        (PAPER_A1, PAPER_B_U1, PAPER_B_D1, PAPER_C1),
        id="EMA",
    ),
    pytest.param(
        "EHSA",
        EHSA_DATASHEET,
        (EHSA_DATASHEET_A, EHSA_DATASHEET_B_U, EHSA_DATASHEET_B_D),
        (PAPER_A2, PAPER_B_U2, PAPER_B_D2, PAPER_C2),
        id="EHSA",
    ),
    pytest.param(
        "EHA",
        EHA_DATASHEET,
        (EHA_DATASHEET_A, EHA_DATASHEET_B_U, EHA_DATASHEET_B_D),
        (PAPER_A3, PAPER_B_U3, PAPER_B_D3, PAPER_C3),
        id="EHA",
    ),
]

DATASHEETS: dict[str, dict[str, object]] = {
    "EMA": EMA_DATASHEET,
    "EHSA": EHSA_DATASHEET,
    "EHA": EHA_DATASHEET,
}


def _mask(matrix: np.ndarray) -> NDArray[np.bool_]:
    return np.not_equal(np.asarray(matrix, dtype=np.float64), 0.0)


def _build(
    kind: str, mapping: dict[str, object], agent_id: int = 2, *, require_stable: bool = True
) -> AgentModel:
    return build_from_parameters(
        agent_id,
        kind,
        mapping,
        position_resolution=1e-5,
        disturbance_bound=1.0,
        require_stable=require_stable,
    )


def _max_real_eigenvalue(matrix: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvals(matrix).real))


# --- (a) the paper's parameters reproduce Section 5 ----------------------------------------


@pytest.mark.parametrize(("kind", "builder", "paper_parameters", "expected"), PAPER_CASES)
def test_paper_parameters_reproduce_paper_matrices(
    kind: str,
    builder: Builder,
    paper_parameters: Callable[[], ActuatorParameters],
    expected: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    model = builder(
        1, paper_parameters(), position_resolution=1e-5, disturbance_bound=1.0, name="paper"
    )
    A, B_u, B_d, C = expected
    assert model.kind == kind
    assert model.n_states == A.shape[0]
    # atol=0: a zero of the paper must come out exactly zero.
    np.testing.assert_allclose(model.A, A, rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(model.B_u, B_u, rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(model.B_d, B_d, rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(model.C, C, rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(model.B_f, B_u, rtol=RTOL, atol=0.0)  # B_f = B_u (paper)
    for got, want in ((model.A, A), (model.B_u, B_u), (model.B_d, B_d), (model.C, C)):
        np.testing.assert_array_equal(_mask(got), _mask(want))


@pytest.mark.parametrize(("kind", "builder", "paper_parameters", "expected"), PAPER_CASES)
def test_paper_parameters_through_mapping_give_the_same_model(
    kind: str,
    builder: Builder,
    paper_parameters: Callable[[], ActuatorParameters],
    expected: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    mapping = dataclasses.asdict(paper_parameters())
    model = _build(kind, mapping, agent_id=3)
    np.testing.assert_allclose(model.A, expected[0], rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(model.B_u, expected[1], rtol=RTOL, atol=0.0)
    direct = builder(3, paper_parameters(), position_resolution=1e-5, disturbance_bound=1.0)
    assert model.as_dict() == direct.as_dict()


def test_paper_ema_parameters_are_the_physical_values_behind_the_numbers() -> None:
    p = paper_parameters_ema()
    # worked out by hand from A1, B_u1, B_d1
    expected = {
        "L_EM": 4.13e-3,
        "R_EM": 0.54,
        "K_EM": 0.161,
        "K_m": 0.64,
        "J_EM": 1.136e-3,
        "B_EM": 4.0e-3,
        "r": 9e-4,
        "k_L": 1.6667e10,
    }
    for label, value in expected.items():
        assert getattr(p, label) == pytest.approx(value, rel=1e-4), label


def test_paper_ehsa_parameters_are_the_physical_values_behind_the_numbers() -> None:
    p = paper_parameters_ehsa()
    assert p.spool_order == 1
    assert p.zeta_sv is None
    expected = {
        "m_H": 55.0,
        "B_H": 1.0e4,
        "k_L": 1.0e8,
        "A_H": 1.47015e-3,
        "omega_sv": 1000.0,
        "K_sv": 3.04e-3,
        "beta_H": 7.0e8,  # chosen (only beta_H / V_H is determined)
        "C_H": 0.0,  # chosen (only K_c + C_H is determined)
    }
    for label, value in expected.items():  # the paper prints 5 significant digits
        assert getattr(p, label) == pytest.approx(value, rel=1e-4), label
    k_h = 4.0 * p.beta_H / p.V_H
    assert k_h * p.A_H == pytest.approx(3.2e10, rel=RTOL)
    assert k_h * p.K_Q == pytest.approx(5.8776e13, rel=RTOL)
    assert k_h * (p.K_c + p.C_H) == pytest.approx(598.6395, rel=RTOL)


def test_paper_eha_parameters_use_the_paper_structure() -> None:
    p = paper_parameters_eha()
    assert p.K_m == 0.0  # A3[1,0] = 0
    assert p.K_direct > 0.0  # B_u3[1] = 6.630
    assert p.K_direct / p.J_m == pytest.approx(6.630, rel=RTOL)
    assert p.D_p / p.J_m == pytest.approx(9.95e-5, rel=RTOL)
    assert p.beta_EH == pytest.approx(7.0e8, rel=RTOL)  # chosen (only beta_EH / V_EH is determined)
    assert p.m_EH == pytest.approx(1.0 / 0.0182, rel=RTOL)
    assert p.L_EH == pytest.approx(1.0 / 297.6245, rel=RTOL)


# --- (b) plausible datasheet sets -----------------------------------------------------------


@pytest.mark.parametrize(("kind", "datasheet", "by_hand", "paper"), DATASHEET_CASES)
def test_datasheet_parameters_give_paper_structure_and_stable_model(
    kind: str,
    datasheet: dict[str, object],
    by_hand: tuple[np.ndarray, np.ndarray, np.ndarray],
    paper: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    model = _build(kind, datasheet)
    A, B_u, B_d = by_hand
    np.testing.assert_allclose(model.A, A, rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(model.B_u, B_u, rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(model.B_d, B_d, rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(model.B_f, B_u, rtol=RTOL, atol=0.0)
    for got, want in zip((model.A, model.B_u, model.B_d, model.C), paper, strict=True):
        np.testing.assert_array_equal(_mask(got), _mask(want))
    assert _max_real_eigenvalue(model.A) < 0.0


def test_eha_with_torque_constant_has_the_physical_structure() -> None:
    mapping = {**EHA_DATASHEET, "K_m": 0.05, "K_direct": 0.0}
    model = _build("EHA", mapping)
    assert model.A[1, 0] == pytest.approx(250.0, rel=RTOL)  # K_m / J_m
    np.testing.assert_array_equal(model.B_u.ravel(), [500.0, 0.0, 0.0, 0.0, 0.0])
    assert _max_real_eigenvalue(model.A) < 0.0
    # K_direct defaults to 0
    without = {key: value for key, value in mapping.items() if key != "K_direct"}
    assert _build("EHA", without).as_dict() == model.as_dict()


def test_ehsa_second_order_spool_adds_a_state() -> None:
    model = _build("EHSA", {**EHSA_DATASHEET, "spool_order": 2, "zeta_sv": 0.7})
    first = _build("EHSA", EHSA_DATASHEET)
    assert model.A.shape == (5, 5)
    np.testing.assert_allclose(model.A[:3, :4], EHSA_DATASHEET_A[:3, :4], rtol=RTOL, atol=0.0)
    np.testing.assert_array_equal(model.A[3], [0.0, 0.0, 0.0, 0.0, 1.0])
    # s^2 + 2 zeta omega s + omega^2 with omega = 500, zeta = 0.7
    np.testing.assert_allclose(model.A[4], [0.0, 0.0, 0.0, -250000.0, -700.0], rtol=RTOL)
    np.testing.assert_allclose(model.B_u.ravel(), [0.0, 0.0, 0.0, 0.0, 5000.0], rtol=RTOL)
    np.testing.assert_array_equal(model.C, [[1.0, 0.0, 0.0, 0.0, 0.0]])
    spool_poles = np.sort_complex(np.linalg.eigvals(model.A[3:, 3:]))
    np.testing.assert_allclose(spool_poles, np.sort_complex(np.roots([1.0, 700.0, 250000.0])))
    # same static valve gain K_sv in both orders
    assert model.dc_gain("u") == pytest.approx(first.dc_gain("u"), rel=1e-9)
    assert _max_real_eigenvalue(model.A) < 0.0


def test_no_load_spring_is_only_marginally_stable() -> None:
    mapping = {**EMA_DATASHEET, "k_L": 0.0}
    with pytest.raises(ConfigError, match=r"agents\.2\.A: expected a stable matrix"):
        _build("EMA", mapping)
    model = _build("EMA", mapping, require_stable=False)
    assert _max_real_eigenvalue(model.A) == pytest.approx(0.0, abs=1e-9)


def test_parameters_are_frozen_and_normalised_to_float() -> None:
    p = EMAParameters(L_EM=1e-3, R_EM=1, K_EM=0.1, K_m=0.1, J_EM=1e-3, B_EM=0, r=1e-3, k_L=1e6)
    assert isinstance(p.R_EM, float)
    assert isinstance(p.B_EM, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.L_EM = 2.0  # type: ignore[misc]


# --- (c) bad input --------------------------------------------------------------------------

POSITIVE_FIELDS = (
    [("EMA", "ema", label) for label in ("L_EM", "R_EM", "K_EM", "K_m", "J_EM", "r")]
    + [
        ("EHSA", "ehsa", label)
        for label in ("K_sv", "omega_sv", "K_Q", "A_H", "V_H", "beta_H", "m_H")
    ]
    + [
        ("EHA", "eha", label)
        for label in ("L_EH", "R_EH", "K_EH", "J_m", "D_p", "A_EH", "V_EH", "beta_EH", "m_EH")
    ]
)
NONNEGATIVE_FIELDS = (
    [("EMA", "ema", label) for label in ("B_EM", "k_L")]
    + [("EHSA", "ehsa", label) for label in ("K_c", "C_H", "B_H", "k_L")]
    + [("EHA", "eha", label) for label in ("K_m", "B_m", "C_EH", "B_EH", "k_L", "K_direct")]
)


@pytest.mark.parametrize(("kind", "section", "label"), POSITIVE_FIELDS)
@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_nonpositive_value_names_the_field(kind: str, section: str, label: str, bad: float) -> None:
    mapping = {**DATASHEETS[kind], label: bad}
    message = f"agents.2.{section}.{label}: expected a positive number, got {bad!r}"
    with pytest.raises(ConfigError, match=f"^{re.escape(message)}$"):
        _build(kind, mapping)


@pytest.mark.parametrize(("kind", "section", "label"), NONNEGATIVE_FIELDS)
def test_negative_value_names_the_field(kind: str, section: str, label: str) -> None:
    mapping = {**DATASHEETS[kind], label: -1.0}
    message = f"agents.2.{section}.{label}: expected a non-negative number, got -1.0"
    with pytest.raises(ConfigError, match=f"^{re.escape(message)}$"):
        _build(kind, mapping)


@pytest.mark.parametrize("bad", ["abc", None, True, math.nan, math.inf, [1.0]])
def test_non_numbers_are_refused(bad: object) -> None:
    with pytest.raises(ConfigError, match=r"^agents\.2\.ehsa\.V_H: expected a positive number"):
        _build("EHSA", {**EHSA_DATASHEET, "V_H": bad})


def test_a_bad_parameter_names_the_field_the_expected_and_the_seen() -> None:
    with pytest.raises(ConfigError) as info:
        _build("EHSA", {**EHSA_DATASHEET, "V_H": -1.0})
    assert str(info.value) == "agents.2.ehsa.V_H: expected a positive number, got -1.0"
    assert isinstance(info.value, ValueError)


def test_dataclass_alone_names_the_field() -> None:
    mapping = {**EMA_DATASHEET, "L_EM": 0}
    with pytest.raises(ConfigError, match=r"^ema\.L_EM: expected a positive number, got 0$"):
        EMAParameters(**mapping)  # type: ignore[arg-type]


@pytest.mark.parametrize(("kind", "section"), [("EMA", "ema"), ("EHSA", "ehsa"), ("EHA", "eha")])
def test_missing_key_is_named(kind: str, section: str) -> None:
    mapping = dict(DATASHEETS[kind])
    dropped = next(iter(mapping))
    del mapping[dropped]
    with pytest.raises(ConfigError, match=rf"^agents\.2\.{section}: .*missing {dropped}$"):
        _build(kind, mapping)


@pytest.mark.parametrize(("kind", "section"), [("EMA", "ema"), ("EHSA", "ehsa"), ("EHA", "eha")])
def test_unknown_key_is_named(kind: str, section: str) -> None:
    mapping = {**DATASHEETS[kind], "inductance": 1.0}
    with pytest.raises(ConfigError, match=rf"^agents\.2\.{section}: .*unknown 'inductance'$"):
        _build(kind, mapping)


@pytest.mark.parametrize("kind", ["EMB", "ema", "", None])
def test_unknown_kind_lists_the_known_kinds(kind: object) -> None:
    with pytest.raises(ConfigError) as info:
        _build(kind, EMA_DATASHEET)  # type: ignore[arg-type]
    message = str(info.value)
    assert message.startswith("agents.2.kind: expected one of EMA, EHSA, EHA, got")
    assert repr(kind) in message


def test_mapping_that_is_not_a_mapping() -> None:
    with pytest.raises(ConfigError, match=r"^agents\.2\.ema: expected a mapping"):
        _build("EMA", [1.0, 2.0])  # type: ignore[arg-type]


def test_eha_needs_a_path_from_the_input_to_the_speed() -> None:
    with pytest.raises(ConfigError, match=r"^agents\.2\.eha\.K_m: expected K_m or K_direct"):
        _build("EHA", {**EHA_DATASHEET, "K_m": 0.0, "K_direct": 0.0})


@pytest.mark.parametrize(
    ("extra", "pattern"),
    [
        ({"spool_order": 3}, r"^agents\.2\.ehsa\.spool_order: expected 1 or 2, got 3$"),
        ({"spool_order": True}, r"^agents\.2\.ehsa\.spool_order: expected 1 or 2, got True$"),
        ({"spool_order": 2}, r"^agents\.2\.ehsa\.zeta_sv: expected a positive number .*None$"),
        (
            {"spool_order": 2, "zeta_sv": -0.5},
            r"^agents\.2\.ehsa\.zeta_sv: expected a positive number, got -0\.5$",
        ),
        ({"zeta_sv": 0.7}, r"^agents\.2\.ehsa\.zeta_sv: expected no value with spool_order 1"),
    ],
)
def test_spool_order_and_damping(extra: dict[str, object], pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        _build("EHSA", {**EHSA_DATASHEET, **extra})


def test_builder_refuses_parameters_of_another_kind() -> None:
    with pytest.raises(ConfigError, match=r"^agents\.1: expected EMAParameters, got EHAParameters"):
        build_ema(
            1,
            paper_parameters_eha(),  # type: ignore[arg-type]
            position_resolution=1e-5,
            disturbance_bound=1.0,
        )


def test_parameters_from_mapping_without_prefix() -> None:
    with pytest.raises(ConfigError, match=r"^eha\.V_EH: expected a positive number, got 0\.0$"):
        parameters_from_mapping("EHA", {**EHA_DATASHEET, "V_EH": 0.0})
    params = parameters_from_mapping("EHSA", EHSA_DATASHEET)
    assert isinstance(params, EHSAParameters)
    assert not isinstance(params, EHAParameters)


def test_model_level_errors_still_name_the_agent() -> None:
    with pytest.raises(ConfigError, match=r"^agents\.4\.position_resolution"):
        build_from_parameters(
            4, "EMA", EMA_DATASHEET, position_resolution=0.0, disturbance_bound=1.0
        )
