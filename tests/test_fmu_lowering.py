"""Modelica -> explicit ODE (fmus.modelica): rumoca's DAE solved for ẋ and z.

No FMU is built here; the lowered CasADi functions are checked against the paper's
equations written out by hand, and unsupported models are refused with a reason.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

pytest.importorskip("rumoca")

from fmus.modelica import ModelicaError, causalise, lower  # noqa: E402
from tests.conftest import ROOT  # noqa: E402

FMUS = ROOT / "fmus"

# paper section 5.2, written independently of fmus/DiffDriveRobot.mo
MC, MR, RK, RW, IC, IX, II = 1.73, 0.0368, 0.12, 0.035, 0.01814878, 2.254e-5, 1.1466e-5
D1 = IC * RW / (2 * RK) + IX * RK / RW + RK * RW * MR + II * RW / RK
D2, D3, D4 = RK / RW, (RW / 2) * (MC + 2 * MR + 2 / RW**2 * IX), 1 / RW


def defaults(m) -> np.ndarray:
    p = np.array([v.start if v.causality == "parameter" else np.nan for v in m.parameters])
    return np.array(m.calc(p)).ravel()


def test_causalise_solves_a_triangular_system_and_an_algebraic_loop():
    w = ca.SX.sym("w", 4)
    x = ca.SX.sym("x")
    # w0 + w1 = x, w0 - 2 w1 = 1 (a loop), w2 = w0 * w1 (nonlinear in solved unknowns only), 3 w3 = w2
    res = ca.vertcat(w[0] + w[1] - x, w[0] - 2 * w[1] - 1, w[2] - w[0] * w[1], 3 * w[3] - w[2])
    sol = ca.Function("s", [x], [causalise(res, w)])
    got = np.array(sol(4.0)).ravel()
    w1 = (4.0 - 1.0) / 3.0
    w0 = 4.0 - w1
    np.testing.assert_allclose(got, [w0, w1, w0 * w1, w0 * w1 / 3], rtol=1e-15)


def test_causalise_refuses_nonlinear_unknowns_by_name():
    w = ca.SX.sym("w", 2)
    res = ca.vertcat(w[0] ** 3 + w[0] - 1, w[1] - w[0])
    with pytest.raises(ModelicaError, match="nonlinear in a"):
        causalise(res, w, ["a", "b"])


def test_unicycle_lowers_to_eq_1():
    m = lower(FMUS / "Unicycle.mo", "Unicycle")
    assert [v.name for v in m.states] == ["x", "y", "theta"]
    assert [v.causality for v in m.states] == ["output"] * 3
    assert [v.name for v in m.inputs] == ["v_d", "omega_d"]
    assert [(v.name, v.causality) for v in m.parameters] == [(n, "parameter") for n in ("x0", "y0", "theta0")]
    p = np.array([1.0, -2.0, 0.3])
    np.testing.assert_array_equal(np.array(m.start(m.calc(p))).ravel(), p)
    xdot = np.array(m.ode(0.0, [1.0, 2.0, 0.7], [0.3, -0.2], p)).ravel()
    np.testing.assert_allclose(xdot, [0.3 * math.cos(0.7), 0.3 * math.sin(0.7), -0.2], rtol=1e-15)


def test_multibody_constants_and_derivatives_match_the_paper():
    m = lower(FMUS / "DiffDriveRobot.mo", "DiffDriveRobot")
    p = defaults(m)
    names = [v.name for v in m.parameters]
    got = dict(zip(names, p))
    for k, want in (("d1", D1), ("d2", D2), ("d3", D3), ("d4", D4), ("pi_l.Kp", 0.05), ("pi_r.Ki", 0.5)):
        assert got[k] == pytest.approx(want, rel=1e-14), k
    calc = {v.name for v in m.parameters if v.causality == "calculatedParameter"}
    assert calc == {"d1", "d2", "d3", "d4", "pi_l.Kp", "pi_l.Ki", "pi_r.Kp", "pi_r.Ki"}
    # a state away from rest: x, y, θ, φ_l, φ_r, ω_l, ω_r, q_l, q_r
    s = [1.0, 2.0, 0.4, 3.0, 4.0, 5.0, 7.0, 0.01, -0.02]
    v, w = 0.25, -0.3
    xdot = np.array(m.ode(0.0, s, [v, w], p)).ravel()
    el, er = (v - RK * w) / RW - s[5], (v + RK * w) / RW - s[6]
    ml, mr = 0.05 * el + 0.5 * s[7], 0.05 * er + 0.5 * s[8]
    vc = (s[6] + s[5]) * RW / 2  # the paper's minus sign is a typo
    want = [vc * math.cos(s[2]), vc * math.sin(s[2]), (s[6] - s[5]) * RW / (2 * RK), s[5], s[6],
            ((D1 * D4 + D2 * D3) * ml + (D1 * D4 - D2 * D3) * mr) / (2 * D1 * D3),
            ((D1 * D4 - D2 * D3) * ml + (D1 * D4 + D2 * D3) * mr) / (2 * D1 * D3), el, er]
    np.testing.assert_allclose(xdot, want, rtol=1e-13)
    # initial pose parameters set the pose states; the wheels start at rest
    p2 = p.copy()
    p2[names.index("x0")], p2[names.index("theta0")] = 1.5, -0.7
    x0 = np.array(m.start(m.calc(p2))).ravel()
    np.testing.assert_array_equal(x0, [1.5, 0, -0.7, 0, 0, 0, 0, 0, 0])


def test_changing_an_independent_parameter_updates_the_calculated_ones():
    m = lower(FMUS / "DiffDriveRobot.mo", "DiffDriveRobot")
    names = [v.name for v in m.parameters]
    p = defaults(m)
    p[names.index("r_w")] = 0.05
    p[names.index("Kp")] = 0.1
    got = dict(zip(names, np.array(m.calc(p)).ravel()))
    assert got["d2"] == pytest.approx(RK / 0.05) and got["d4"] == pytest.approx(20.0)
    assert got["pi_l.Kp"] == got["pi_r.Kp"] == 0.1


@pytest.mark.parametrize("source, fragment", [
    ("model Bad\n  Real x(start = 1, fixed = true);\n  Real z;\nequation\n  z^3 + z = x;\n"
     "  der(x) = -z;\nend Bad;\n", "nonlinear in z"),
    ("model Bad\n  Real x(start = 1, fixed = true);\n  discrete Real n(start = 0, fixed = true);\n"
     "equation\n  der(x) = -x;\n  when x < 0.5 then\n    n = pre(n) + 1;\n  end when;\nend Bad;\n",
     "events, discrete variables"),
    ("model Bad\n  Real x;\nequation\n  der(x) = -x\nend Bad;\n", "unexpected `end`"),  # no ;
])
def test_unsupported_models_are_refused_with_a_reason(tmp_path, source, fragment):
    path = tmp_path / "Bad.mo"
    path.write_text(source)
    with pytest.raises(ModelicaError, match=fragment):
        lower(path, "Bad")
