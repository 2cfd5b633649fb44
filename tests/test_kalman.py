"""The Kalman filter and RTS smoother (``--method kalman`` / ``smoother``).

Checked against independent references: scipy's expm and discrete Riccati
solver, a plain-numpy implementation of the recursion written here, linear
plants simulated with known noise, and the simulated paper scenario's ground
truth.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import scipy.linalg as sla
from click.testing import CliRunner

from epslog.errors import DataError, ParameterError
from epslog.observers import estimate
from epslog.observers import kalman as K
from epslog.observers.kalman_kernels import discretize_exact, expm_small
from epslog.params import default_params, load_params, with_kalman

KNOWN = dict(wheel_velocity_noise=0.002, torque_noise=0.005, motor_torque_noise=0.001,
             driver_torque_q=50.0, rack_force_q=5e5)  # fmt: skip


def known_noise(**changes):
    return K.KalmanNoise(**{**KNOWN, **changes})


def signals(log):
    return log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"]


# --- an independent statement of the model and of the recursion -------------


def plant_matrices(plant):
    """(1a), (1b) and y2 = k_s (phi_s - phi_t) written out here, with T_d, F integrated random walks.

    States: omega_s, omega_t, tau, T_d, dT_d, F, dF.
    """
    Js, ds, ks, dm, rt, rm, Jt = plant.J_s, plant.d_s, plant.k_s, plant.d_m, plant.r_t, plant.r_m, plant.J_t
    A = np.array([
        [-ds / Js, 0, -1 / Js, 1 / Js, 0, 0, 0],
        [0, -dm / Jt, 1 / Jt, 0, 0, -rt / Jt, 0],
        [ks, -ks, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 1, 0, 0],
        [0, 0, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 1],
        [0, 0, 0, 0, 0, 0, 0],
    ], dtype=float)  # fmt: skip
    B = np.array([0, rm / Jt, 0, 0, 0, 0, 0], dtype=float)
    H = np.zeros((2, 7))
    H[0, 0] = H[1, 2] = 1.0
    return A, B, H


def discretize_by_quadrature(A, B, noise, h):
    """Phi, Gam and Qd by Gauss-Legendre quadrature of their integrals (not Van Loan's exponential).

    The integrands are analytic; 24 nodes give every element to near machine precision.
    """
    Phi = sla.expm(A * h)
    nodes, weights = np.polynomial.legendre.leggauss(24)
    s = 0.5 * h * (nodes + 1.0)
    w = 0.5 * h * weights
    E = [sla.expm(A * si) for si in s]
    Gam = sum(wi * (Ei @ B) for wi, Ei in zip(w, E))
    Qc = np.zeros((7, 7))
    Qc[4, 4], Qc[6, 6] = noise.driver_torque_q, noise.rack_force_q
    Qd = sum(wi * (Ei @ Qc @ Ei.T) for wi, Ei in zip(w, E))
    return Phi, Gam, Qd + noise.motor_torque_noise**2 * np.outer(Gam, Gam)


def riccati(plant, noise, h):
    """Steady-state prediction and filtered covariance from scipy's DARE."""
    A, B, H = plant_matrices(plant)
    Phi, _, Qd = discretize_by_quadrature(A, B, noise, h)
    R = np.diag([noise.wheel_velocity_noise**2, noise.torque_noise**2])
    P = sla.solve_discrete_are(Phi.T, H.T, Qd, R)
    S = H @ P @ H.T + R
    return P, P - P @ H.T @ np.linalg.solve(S, H @ P)


def reference_run(t, y1, y2, tm, plant, noise, *, restarts=(), smooth=False, tol=K.STEP_TOLERANCE):
    """Plain-numpy Kalman filter / RTS smoother, full recursion at every step.

    The documented rules: per gap-free segment a nominal step (the median
    step, or the log's if within ``tol``); the covariance of the nominal
    step for steps within ``tol`` of it; for other steps that of the last
    off-nominal step discretized, while within ``tol`` of it, else of the
    step itself; the state prediction always exact (scipy expm for every
    step); Joseph form.
    """
    A, B, H = plant_matrices(plant)
    n = len(t)
    R = np.diag([noise.wheel_velocity_noise**2, noise.torque_noise**2])
    Qc = np.zeros((7, 7))
    Qc[4, 4], Qc[6, 6] = noise.driver_torque_q, noise.rack_force_q

    M = np.zeros((8, 8))
    M[:7, :7], M[:7, 7] = A, B

    @functools.cache
    def transition(h):
        E = sla.expm(M * h)
        return E[:7, :7], E[:7, 7]

    @functools.cache
    def disc(h):
        Phi, Gam = transition(h)
        V = np.block([[-A, Qc], [np.zeros((7, 7)), A.T]])
        F = sla.expm(V * h)
        Qd = F[7:, 7:].T @ F[:7, 7:]
        return Phi, 0.5 * (Qd + Qd.T) + noise.motor_torque_noise**2 * np.outer(Gam, Gam)

    bounds = [0, *sorted(restarts), n]
    h_all = np.median(np.concatenate([np.diff(t[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]))
    out = np.empty((n, 3))
    for a, b in zip(bounds[:-1], bounds[1:]):
        h_seg = np.median(np.diff(t[a:b]))
        h0 = h_all if abs(h_seg - h_all) <= tol * h_all else h_seg
        Phi0, Qd0 = disc(h0)
        local = None  # (h1, Phi1, Qd1)
        P_ss = sla.solve_discrete_are(Phi0.T, H.T, Qd0, R)
        x = np.zeros(7)
        x[0], x[1], x[2] = y1[a], y1[a], y2[a]
        x[3] = plant.d_s * y1[a] + y2[a]
        x[5] = (y2[a] + plant.r_m * tm[a] - plant.d_m * y1[a]) / plant.r_t
        P = np.diag(100.0 * np.diag(P_ss))
        xs_f, xs_p, Ps_f, Ps_p, Phis = [x], [x], [P], [P], [None]
        for k in range(a + 1, b):
            h = t[k] - t[k - 1]
            if abs(h - h0) <= tol * h0:
                Phi_c, Qd_c = Phi0, Qd0
            else:
                if local is None or abs(h - local[0]) > tol * local[0]:
                    local = (h, *disc(h))
                Phi_c, Qd_c = local[1:]
            Phi, Gam = transition(h)
            xp = Phi @ x + Gam * tm[k - 1]
            Pp = Phi_c @ P @ Phi_c.T + Qd_c
            S = H @ Pp @ H.T + R
            Kg = Pp @ H.T @ np.linalg.inv(S)
            x = xp + Kg @ (np.array([y1[k], y2[k]]) - H @ xp)
            IKH = np.eye(7) - Kg @ H
            P = IKH @ Pp @ IKH.T + Kg @ R @ Kg.T
            xs_f.append(x), xs_p.append(xp), Ps_f.append(P), Ps_p.append(Pp), Phis.append(Phi_c)
        xs = list(xs_f)
        if smooth:
            for k in range(b - a - 2, -1, -1):
                G = Ps_f[k] @ Phis[k + 1].T @ np.linalg.inv(Ps_p[k + 1])
                xs[k] = xs_f[k] + G @ (xs[k + 1] - xs_p[k + 1])
        out[a:b] = np.array(xs)[:, [3, 1, 5]]
    return out


def simulate_linear(plant, noise, *, n, h=1e-3, seed=0):
    """Samples of the discrete model itself, driven by Gaussian noise of the given levels."""
    rng = np.random.default_rng(seed)
    A, B, H = plant_matrices(plant)
    no_tm = K.KalmanNoise(**{**KNOWN, "driver_torque_q": noise.driver_torque_q,
                             "rack_force_q": noise.rack_force_q, "motor_torque_noise": 0.0})  # fmt: skip
    Phi, Gam, Qd = discretize_by_quadrature(A, B, no_tm, h)
    w, V = np.linalg.eigh(Qd)
    L = V * np.sqrt(np.clip(w, 0, None))
    t = np.arange(n) * h
    u = 0.2 * np.sin(2 * np.pi * 0.7 * t)
    x = np.zeros(7)
    X = np.empty((n, 7))
    for k in range(n):
        X[k] = x
        x = Phi @ x + Gam * u[k] + L @ rng.standard_normal(7)
    y1 = X[:, 0] + rng.normal(0, noise.wheel_velocity_noise, n)
    y2 = X[:, 2] + rng.normal(0, noise.torque_noise, n)
    tm = u + rng.normal(0, noise.motor_torque_noise, n)  # the plant got u; the log has it with noise
    return t, y1, y2, tm, X


# --- discretization -----------------------------------------------------------


def test_compiled_expm_and_discretization_match_scipy(params):
    rng = np.random.default_rng(4)
    for scale in (0.01, 1.0, 30.0):  # no squaring, some, many
        M = rng.normal(size=(8, 8)) * scale
        np.testing.assert_allclose(expm_small(M), sla.expm(M), rtol=1e-11, atol=1e-13 * np.abs(sla.expm(M)).max())
    A, B, _ = plant_matrices(params.plant)
    noise = known_noise()
    for h in (5e-4, 1e-3, 2e-3, 0.05):
        Phi, Gam, Qd = discretize_by_quadrature(A, B, noise, h)
        gqg = np.zeros((7, 7))
        gqg[4, 4], gqg[6, 6] = noise.driver_torque_q, noise.rack_force_q
        phi, gam, qd = np.empty((7, 7)), np.empty(7), np.empty((7, 7))
        discretize_exact(A, B, gqg, noise.motor_torque_noise**2, h, phi, gam, qd)
        np.testing.assert_allclose(phi, Phi, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(gam, Gam, rtol=1e-9, atol=1e-14)
        scale = np.sqrt(np.outer(np.diag(Qd), np.diag(Qd)))
        assert np.max(np.abs(qd - Qd) / scale) < 1e-8
        # and so does the library's model built from the parameters
        Phi2, _, Qd2 = K.discretize(K.continuous_model(params.plant), noise, h)
        np.testing.assert_allclose(Phi2, Phi, rtol=1e-10, atol=1e-12)
        assert np.max(np.abs(Qd2 - Qd) / scale) < 1e-8


@pytest.mark.parametrize("q_d, q_f", [(50.0, 5e5), (1e-3, 1.0), (1e5, 1e12)])
@pytest.mark.parametrize("h", [5e-4, 1e-3, 2e-3])
def test_doubling_riccati_solver_matches_scipy(params, q_d, q_f, h):
    noise = known_noise(driver_torque_q=q_d, rack_force_q=q_f)
    P_prior, P_post = riccati(params.plant, noise, h)
    ss = K.solve_steady_state(K.continuous_model(params.plant), noise, h)
    for got, want in ((ss.P_prior, P_prior), (ss.P_post, P_post)):
        assert np.max(np.abs(got - want) / np.sqrt(np.outer(np.diag(want), np.diag(want)))) < 1e-8


# --- the filter on a linear plant with known noise ------------------------------


@pytest.fixture(scope="module")
def linear_data(params):
    noise = known_noise()
    return noise, simulate_linear(params.plant, noise, n=40_000, seed=11)


def test_filter_reaches_the_riccati_steady_state(params, linear_data):
    noise, (t, y1, y2, tm, X) = linear_data
    _, P_post = riccati(params.plant, noise, 1e-3)
    res = K.run_kalman(t, y1, y2, tm, params, noise=noise, steady_state=False)
    assert res.stats.full_steps == len(t) - 1  # the recursion ran all along
    scale = np.sqrt(np.outer(np.diag(P_post), np.diag(P_post)))
    assert np.max(np.abs(res.covariance - P_post) / scale) < 1e-6
    # ... and that covariance is the real one: the errors have those variances
    late = slice(2000, None)
    for est, i in ((res.driver_torque, 3), (res.shaft_velocity, 1), (res.rack_force, 5)):
        var = np.mean((est[late] - X[late, i]) ** 2)
        assert var == pytest.approx(P_post[i, i], rel=0.15)
    # the steady-state shortcut gives the same estimates, with few full steps
    fast = K.run_kalman(t, y1, y2, tm, params, noise=noise)
    assert fast.stats.full_steps < 2000
    for a, b in ((fast.driver_torque, res.driver_torque), (fast.rack_force, res.rack_force)):
        assert np.max(np.abs(a - b)) < 1e-5 * np.max(np.abs(b))


def test_likelihood_fit_recovers_the_process_noise(params, linear_data):
    noise, (t, y1, y2, tm, _) = linear_data
    given = with_kalman(params, wheel_velocity_noise=noise.wheel_velocity_noise, torque_noise=noise.torque_noise,
                        motor_torque_noise=noise.motor_torque_noise)  # fmt: skip
    fitted = K.resolve_noise(t, y1, y2, tm, given)
    assert fitted.derived == ("driver_torque_q", "rack_force_q")
    assert abs(math.log10(fitted.driver_torque_q / noise.driver_torque_q)) < 0.15
    assert abs(math.log10(fitted.rack_force_q / noise.rack_force_q)) < 0.15
    # the sensor noise from the high-frequency residual, when not given
    derived = K.resolve_noise(t, y1, y2, tm, params)
    assert derived.wheel_velocity_noise == pytest.approx(noise.wheel_velocity_noise, rel=0.05)
    assert derived.torque_noise == pytest.approx(noise.torque_noise, rel=0.05)


# --- the smoother ------------------------------------------------------------


def simulate_random_walk_inputs(plant, *, runs, n, rng, h=1e-3, sub=5):
    """The plant (1) by RK4 with T_d and F independent random walks (Wiener processes); ``runs`` at once."""
    J_t = plant.J_t
    d = h / sub
    t = np.arange(n) * h
    u = 0.2 * np.sin(2 * np.pi * 0.7 * t)
    om_s, om_t, tau = (np.zeros(runs) for _ in range(3))
    Td, F = np.zeros(runs), np.zeros(runs)
    out = np.empty((n, 5, runs))

    def f(ws, wt, ta, Td, F, Tm):
        return ((Td - ta - plant.d_s * ws) / plant.J_s,
                (ta + plant.r_m * Tm - plant.d_m * wt - plant.r_t * F) / J_t,
                plant.k_s * (ws - wt))  # fmt: skip

    for k in range(n):
        out[k] = om_s, om_t, tau, Td, F
        for _ in range(sub):
            Td_next = Td + rng.normal(0, math.sqrt(2.0 * d), runs)  # 2 Nm^2/s
            F_next = F + rng.normal(0, math.sqrt(2e4 * d), runs)  # 2e4 N^2/s
            Td_mid, F_mid = 0.5 * (Td + Td_next), 0.5 * (F + F_next)
            x = (om_s, om_t, tau)
            k1 = f(*x, Td, F, u[k])
            k2 = f(*(a + 0.5 * d * b for a, b in zip(x, k1)), Td_mid, F_mid, u[k])
            k3 = f(*(a + 0.5 * d * b for a, b in zip(x, k2)), Td_mid, F_mid, u[k])
            k4 = f(*(a + d * b for a, b in zip(x, k3)), Td_next, F_next, u[k])
            om_s, om_t, tau = (a + d / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4))
            Td, F = Td_next, F_next
    return t, u, out


def test_smoother_estimate_of_random_walk_inputs_is_unbiased(params):
    rng = np.random.default_rng(5)
    runs, n = 32, 1500
    t, u, truth = simulate_random_walk_inputs(params.plant, runs=runs, n=n, rng=rng)
    noisy = [(truth[:, 0, r] + rng.normal(0, 0.002, n), truth[:, 2, r] + rng.normal(0, 0.005, n),
              u + rng.normal(0, 0.001, n)) for r in range(runs)]  # fmt: skip
    # noise levels derived from the first run's log, then kept
    noise = K.resolve_noise(t, *noisy[0], params)
    late = t >= 0.2

    def errors(offset=0.0):
        err_td, err_f, rms_filter = [], [], []
        for r, (y1, y2, tm) in enumerate(noisy):
            s = K.run_kalman(t, y1, y2 + offset, tm, params, noise=noise, smoother=True)
            err_td.append(s.driver_torque[late] - truth[late, 3, r])
            err_f.append(s.rack_force[late] - truth[late, 4, r])
            if offset == 0.0 and r < 5:
                f = K.run_kalman(t, y1, y2, tm, params, noise=noise)
                rms_filter.append(np.sqrt(np.mean((f.driver_torque[late] - truth[late, 3, r]) ** 2)))
        return np.array(err_td), np.array(err_f), rms_filter

    err_td, err_f, rms_filter = errors()
    assert np.std(truth[-1, 3]) > 0.5 and np.std(truth[-1, 4]) > 50  # the inputs really wander
    for err in (err_td, err_f):
        bias = err.mean()
        se = err.mean(axis=1).std(ddof=1) / math.sqrt(runs)  # runs are independent
        assert abs(bias) < 4 * se
        assert abs(bias) < 0.05 * np.sqrt(np.mean(err**2))
    assert np.sqrt(np.mean(err_td[:5] ** 2)) < 0.8 * np.mean(rms_filter)  # it sees the future
    # the check sees a bias when there is one: a 0.01 Nm offset of the torque sensor
    off_td, _, _ = errors(offset=0.01)
    se = off_td.mean(axis=1).std(ddof=1) / math.sqrt(runs)
    assert off_td.mean() == pytest.approx(0.01, rel=0.3) and abs(off_td.mean()) > 4 * se


# --- causality, restarts, the compiled loops -----------------------------------


def test_filter_is_causal_and_smoother_is_not(params, short_log):
    t, y1, y2, tm = signals(short_log)
    j = 1500
    y1b = y1.copy()
    y1b[j] += 0.05
    noise = known_noise()
    for smoother in (False, True):
        a = K.run_kalman(t, y1, y2, tm, params, noise=noise, smoother=smoother)
        b = K.run_kalman(t, y1b, y2, tm, params, noise=noise, smoother=smoother)
        for x, z in ((a.driver_torque, b.driver_torque), (a.rack_force, b.rack_force)):
            assert x[j] != z[j]
            if smoother:
                assert np.any(x[:j] != z[:j])
                assert abs(x[j - 1] - z[j - 1]) > 1e-6 * np.max(np.abs(x))
            else:
                np.testing.assert_array_equal(x[:j], z[:j])
                assert x[j] != z[j]


def irregular(short_log):
    """``short_log``'s signals on a time base with jitter, off-nominal steps, a stretch at another rate, a restart.

    The steps take few distinct values, so that the reference can reuse its exponentials.
    """
    _, y1, y2, tm = (np.array(a) for a in signals(short_log))
    n = 2400
    rng = np.random.default_rng(9)
    h = 1e-3 * (1.0 + rng.choice([-0.08, -0.03, 0.0, 0.02, 0.05, 0.09], n - 1))  # within the 10 % tolerance
    h[300] = 1.3e-3  # one long step
    h[301] = 0.8e-3  # and a short one
    h[900:1100] = 1.6e-3 * (1.0 + rng.choice([-0.06, 0.0, 0.07], 200))  # a stretch at another rate
    t = np.concatenate([[0.0], np.cumsum(h)])
    return t, y1[:n], y2[:n], tm[:n], (1700,)


@pytest.mark.parametrize("smoother", [False, True])
def test_compiled_loops_match_numpy_reference(params, short_log, smoother):
    t, y1, y2, tm, restarts = irregular(short_log)
    noise = known_noise()
    got = K.run_kalman(t, y1, y2, tm, params, noise=noise, smoother=smoother, restarts=restarts)
    assert got.stats.exact_discretizations >= 3  # the off-nominal paths ran
    assert got.stats.full_steps < len(t) / 2  # and the steady-state one
    want = reference_run(t, y1, y2, tm, params.plant, noise, restarts=restarts, smooth=smoother)
    for i, est in enumerate((got.driver_torque, got.shaft_velocity, got.rack_force)):
        peak = np.max(np.abs(want[:, i]))
        assert np.max(np.abs(est - want[:, i])) < 1e-6 * peak


def test_restart_starts_afresh(params, short_log):
    _, y1, y2, tm = signals(short_log)
    t = np.arange(len(y1)) * 1e-3  # regular, so that every part has the same nominal step
    r = 1200
    noise = known_noise()
    for smoother in (False, True):
        whole = K.run_kalman(t, y1, y2, tm, params, noise=noise, smoother=smoother, restarts=(r,))
        after = K.run_kalman(t[r:], y1[r:], y2[r:], tm[r:], params, noise=noise, smoother=smoother)
        before = K.run_kalman(t[:r], y1[:r], y2[:r], tm[:r], params, noise=noise, smoother=smoother)
        for part, sl in ((after, slice(r, None)), (before, slice(None, r))):
            for a, b in ((whole.driver_torque, part.driver_torque), (whole.rack_force, part.rack_force)):
                assert np.max(np.abs(a[sl] - b)) < 1e-9 * np.max(np.abs(b))
        if not smoother:
            # the filter's first estimate after the restart is its quasi-static initial state, as at sample 0
            p = params.plant
            assert whole.driver_torque[r] == pytest.approx(p.d_s * y1[r] + y2[r], rel=1e-12)
            assert whole.rack_force[r] == pytest.approx((y2[r] + p.r_m * tm[r] - p.d_m * y1[r]) / p.r_t, rel=1e-12)


# --- noise levels from the log ----------------------------------------------------


def test_sensor_noise_from_the_high_frequency_residual():
    rng = np.random.default_rng(8)
    t = np.arange(20_000) * 1e-3
    smooth = 2.0 * np.sin(2 * np.pi * (0.2 + 0.3 * t) * t)  # chirp up to 12 Hz
    x = smooth + rng.normal(0, 0.01, t.size)
    x[5000] += 5.0  # a glitch does not count as noise
    assert K.sensor_noise(x, bounds=[0, t.size], name="torsion_bar_torque", source="s") == pytest.approx(0.01, rel=0.03)
    # a gap between segments is not differenced across
    y = x.copy()
    y[10_000:] += 100.0
    assert K.sensor_noise(y, bounds=[0, 10_000, t.size], name="torsion_bar_torque", source="s") == pytest.approx(
        0.01, rel=0.03
    )
    # noise below the resolution: the quantization noise
    q = 0.01 * np.round((smooth + rng.normal(0, 0.0005, t.size)) / 0.01)
    assert K.sensor_noise(q, bounds=[0, t.size], name="wheel_velocity", source="s") >= 0.01 / math.sqrt(12) * 0.999
    with pytest.raises(DataError, match=r"log\.csv: channel 'motor_torque' is constant.*kalman\.motor_torque_noise"):
        K.sensor_noise(np.zeros(100), bounds=[0, 100], name="motor_torque", source="log.csv")
    with pytest.raises(DataError, match="too few samples"):
        K.sensor_noise(np.arange(10.0), bounds=[0, 10], name="wheel_velocity", source="log.csv")


def test_noise_levels_derive_from_the_log_only(params):
    from epslog.sim import simulate

    log = simulate("lane_change", params, rng=np.random.default_rng(2), duration=3.0)
    est = estimate(log, params, method="kalman")
    assert est.diagnostics["noise"].derived == tuple(f for f in KNOWN)
    sens = log.metadata["sensors"]
    assert est.diagnostics["noise"].wheel_velocity_noise == pytest.approx(
        math.hypot(sens["wheel_velocity"]["noise"], sens["wheel_velocity"]["resolution"] / math.sqrt(12)), rel=0.1
    )
    assert est.diagnostics["noise"].torque_noise == pytest.approx(
        math.hypot(sens["torsion_bar_torque"]["noise"], sens["torsion_bar_torque"]["resolution"] / math.sqrt(12)),
        rel=0.1,
    )
    # reference and ground-truth channels play no part
    stripped = type(log)(time=log.time, channels={k: log[k] for k in ("wheel_velocity", "torsion_bar_torque",
                                                                      "motor_torque")})  # fmt: skip
    again = estimate(stripped, params, method="kalman")
    np.testing.assert_array_equal(again.rack_force, est.rack_force)
    # values given in [kalman] are used as they are
    given = estimate(log, with_kalman(params, torque_noise=0.02, rack_force_q=1e7), method="kalman")
    assert given.diagnostics["noise"].torque_noise == 0.02 and given.diagnostics["noise"].rack_force_q == 1e7
    assert "torque_noise" not in given.diagnostics["noise"].derived and "driver_torque_q" in given.diagnostics["noise"].derived


def test_derived_noise_frozen_in_a_parameter_file_gives_the_same_run(tmp_path, params, short_log):
    from dataclasses import replace

    est = estimate(short_log, params, method="kalman")
    path = tmp_path / "frozen.toml"
    path.write_text(replace(params, kalman=est.diagnostics["noise"].to_params()).to_toml())
    again = estimate(short_log, load_params(path), method="kalman")
    assert again.diagnostics["noise"].derived == ()  # nothing left to derive: the run no longer looks at the whole log
    np.testing.assert_array_equal(again.rack_force, est.rack_force)
    np.testing.assert_array_equal(again.driver_torque, est.driver_torque)


# --- accuracy on the paper scenario ---------------------------------------------


def test_paper_scenario_smoother_beats_every_causal_method(params, paper_log):
    log = paper_log
    late = log.time >= 1.0

    def rel(est, truth):
        return np.sqrt(np.mean((est[late] - truth[late]) ** 2)) / np.max(np.abs(truth[late]))

    errs = {}
    for method in ("implicit", "euler", "kalman", "smoother"):
        e = estimate(log, params, method=method)
        errs[method] = (rel(e.driver_torque, log["driver_torque"]), rel(e.rack_force, log["rack_force_true"]))
        if method in ("kalman", "smoother"):
            assert np.all(np.isnan(e.kappa5)) and "gains" not in e.diagnostics
    for q in (0, 1):
        best_causal = min(errs[m][q] for m in ("implicit", "euler", "kalman"))
        assert errs["smoother"][q] <= 0.5 * best_causal
        assert errs["kalman"][q] < errs["implicit"][q]  # the honest peer, with noise from the log


# --- parameter file and command line ------------------------------------------------


def test_kalman_table_in_parameter_files(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[kalman]\ntorque_noise = 0.004\nrack_force_q = 2e6\n")
    p = load_params(path)
    assert p.kalman.torque_noise == 0.004 and p.kalman.rack_force_q == 2e6
    assert p.kalman.wheel_velocity_noise is None  # derived from the log
    assert default_params().kalman == type(p.kalman)()
    again = tmp_path / "again.toml"
    again.write_text(p.to_toml())
    assert load_params(again).kalman == p.kalman
    assert not any(ln.startswith("driver_torque_q") for ln in p.to_toml().splitlines())  # derived: not set
    for text, message in (
        ("[kalman]\ntorque_noise = 0\n", "'kalman.torque_noise' must be positive"),
        ("[kalman]\ntorque_noise = -1e-3\n", "'kalman.torque_noise' must be positive"),
        ('[kalman]\nrack_force_q = "big"\n', "'kalman.rack_force_q' must be a number"),
        ("[kalman]\ntorque_nois = 1\n", "unknown key 'torque_nois' in [kalman]; did you mean 'torque_noise'"),
    ):
        path.write_text(text)
        with pytest.raises(ParameterError) as info:
            load_params(path)
        assert message in str(info.value) and str(path) in str(info.value)


def test_warm_up_runs_without_a_real_log():
    K.warm_up()  # what a batch worker's initializer can call: no noise derivation from its dummy signals
    with pytest.raises(DataError, match="channel 'wheel_velocity' is constant"):
        estimate(log_of_zeros(), default_params(), method="kalman")


def log_of_zeros():
    from epslog.log import Log

    t = np.arange(100) * 1e-3
    return Log(time=t, channels={k: np.zeros(100) for k in ("wheel_velocity", "torsion_bar_torque", "motor_torque")},
               source="zeros.csv")  # fmt: skip


def test_cli_estimate_with_the_kalman_methods(tmp_path, canonical_csv):
    import pyarrow.csv as pacsv

    from epslog.cli import cli

    for method in ("kalman", "smoother"):
        out = tmp_path / f"{method}.csv"
        res = CliRunner().invoke(cli, ["estimate", str(canonical_csv), "-o", str(out), "--method", method])
        assert res.exit_code == 0, res.output
        table = pacsv.read_csv(out)
        assert table.column_names == ["time", "driver_torque_est", "shaft_velocity_est", "rack_force_est", "kappa5"]
        assert table["kappa5"].null_count == table.num_rows  # NaN in the file: no adaptive gain
        assert np.all(np.isfinite(table["rack_force_est"].to_numpy()))
    bad = tmp_path / "bad.toml"
    bad.write_text("[kalman]\nwheel_velocity_noise = 0\n")
    res = CliRunner().invoke(cli, ["estimate", str(canonical_csv), "-o", str(tmp_path / "x.csv"),
                                   "--method", "kalman", "--params", str(bad)])  # fmt: skip
    assert res.exit_code == 3
    assert res.output.strip().splitlines() == [f"Error: {bad}: 'kalman.wheel_velocity_noise' must be positive, got 0.0"]
    assert not (tmp_path / "x.csv").exists()
    # a constant channel: its noise cannot be measured, and the message says what to set
    import pyarrow as pa

    table = pacsv.read_csv(canonical_csv)
    const = tmp_path / "const.csv"
    cols = {name: table[name].to_numpy() for name in table.column_names}
    cols["motor_torque"] = np.zeros(table.num_rows)
    pacsv.write_csv(pa.table(cols), const)
    res = CliRunner().invoke(cli, ["estimate", str(const), "-o", str(tmp_path / "y.csv"), "--method", "smoother"])
    assert res.exit_code == 3
    assert "channel 'motor_torque' is constant" in res.output and "kalman.motor_torque_noise" in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert "Traceback" not in res.output
