"""Per-step cost of the SMW Newmark kernel against the reference solver, a bare banded solve and
an explicit central-difference integrator of the same model (issue 6).

Standard case: ballasted_uic60 (4 elements per sleeper bay), full_car_hs (4 wheelsets), nonlinear
Hertz contact, German low-disturbance irregularity 3-25 m, 300 km/h, 60 m evaluation window,
dt = 5e-5 s.

    python benchmarks/bench_kernel.py [--quick]

Sections printed (and written to benchmarks/results.json under "kernel"):

(a) reference solver vs kernel over the same short stretch, plus the kernel over the full run;
    max relative deviation of contact force and rail displacement between the two;
(b) the floor: one bare ``band_solve`` with the same K0 factor per step, n_steps in one njit loop;
(c) explicit central difference (leapfrog, consistent banded mass, banded Cholesky of M,
    explicit Hertz contact) at 0.9 of its stability limit 2 / omega_max, against the SMW kernel
    over a ladder of time steps, both measured against a fine-dt SMW solution of the peak contact
    force in the window; cost of each to reach 1 % peak error.

Targets: kernel >= 30x faster per step than the reference; kernel per step <= 2x the bare
banded solve.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common  # noqa: E402

from railsweep.kernels import prepare  # noqa: E402
from railsweep.kernels.banded import band_factor, band_solve, band_symv_add  # noqa: E402
from railsweep.kernels.integrate import beam_shape_into, interp_profile  # noqa: E402
from railsweep.kernels.simulation import (contact_vectors, full_matrices,  # noqa: E402
                                          initial_state)
from railsweep.kernels.track import lower_band  # noqa: E402

TARGET_REFERENCE_SPEEDUP = 30.0
TARGET_FLOOR_RATIO = 2.0
PEAK_TOLERANCE = 0.01


# --- (b) the floor ----------------------------------------------------------------------------------

@njit   # not cached: Numba's cache would keep the kernels' code it inlines after they change
def repeated_band_solves(factor, rhs, n_steps):
    """n_steps banded substitutions with the same factor (the rhs is copied back each time so
    the values stay those of a real step and never drift into subnormals)."""
    x = rhs.copy()
    for _ in range(n_steps):
        x[:] = rhs
        band_solve(factor, x)
    return x


@njit(cache=True)
def repeated_copies(rhs, n_steps):
    x = rhs.copy()
    for _ in range(n_steps):
        x[:] = rhs
    return x


# --- (c) explicit central difference ------------------------------------------------------------

@njit   # not cached: Numba's cache would keep the kernels' code it inlines after they change
def central_difference(mass_factor, stiffness, damping, gravity, node_w_dof, node_theta_dof, h,
                       phi, vehicle_mass_inverse, vehicle_stiffness, vehicle_damping,
                       vehicle_gravity, wheel_dof, x_start, hertz_constant, speed, profile_x0,
                       profile_dx, profile, u_t, u_v, dt, n_steps, window_start, window_end,
                       max_contact):
    """Leapfrog central difference of M a + C v + K u = F - sum_i c_i p_i from (u_t, u_v) at rest.

        M a_n = F - K u_n - C v_(n-1/2) - sum_i c_i p_i(delta_i(u_n, t_n)),
        v_(n+1/2) = v_(n-1/2) + dt a_n,   u_(n+1) = u_n + dt v_(n+1/2),

    with the track mass solved by its banded Cholesky factor, the vehicle mass by its dense
    inverse and nonlinear Hertz p = C_H max(delta, 0)^1.5 evaluated explicitly (damping forces
    lag half a step, the usual explicit-code form). max_contact[i] collects the peak force of
    wheel i while it is inside [window_start, window_end]. Returns 0, or 1 if the state blew up.
    """
    n_t = u_t.size
    n_v = u_v.size
    n_w = x_start.size
    n_el = node_w_dof.size - 1
    v_t = np.zeros(n_t)
    v_v = np.zeros(n_v)
    f_t = np.empty(n_t)
    f_v = np.empty(n_v)
    shape = np.empty(4)
    dofs = np.empty(4, np.int64)
    for n in range(n_steps + 1):
        t = n * dt
        for j in range(n_t):
            f_t[j] = gravity[j]
        band_symv_add(stiffness, u_t, f_t, -1.0)
        band_symv_add(damping, v_t, f_t, -1.0)
        for r in range(n_v):
            acc = vehicle_gravity[r]
            for k in range(n_v):
                acc -= vehicle_stiffness[r, k] * u_v[k] + vehicle_damping[r, k] * v_v[k]
            f_v[r] = acc
        for i in range(n_w):
            x = x_start[i] + speed * t
            e = min(max(int(x / h), 0), n_el - 1)
            beam_shape_into(x / h - e, h, phi, shape)
            dofs[0] = node_w_dof[e]
            dofs[1] = node_theta_dof[e]
            dofs[2] = node_w_dof[e + 1]
            dofs[3] = node_theta_dof[e + 1]
            rail = 0.0
            for m in range(4):
                if dofs[m] >= 0:
                    rail += shape[m] * u_t[dofs[m]]
            delta = u_v[wheel_dof[i]] - rail - interp_profile(profile_x0, profile_dx, profile, x)
            force = hertz_constant * delta * np.sqrt(delta) if delta > 0.0 else 0.0
            if window_start <= x <= window_end and force > max_contact[i]:
                max_contact[i] = force
            f_v[wheel_dof[i]] -= force
            for m in range(4):
                if dofs[m] >= 0:
                    f_t[dofs[m]] += force * shape[m]
        if n == n_steps:
            break
        band_solve(mass_factor, f_t)                 # f_t <- M^-1 f_t = a_t
        for r in range(n_v):
            acc = 0.0
            for k in range(n_v):
                acc += vehicle_mass_inverse[r, k] * f_v[k]
            v_v[r] += dt * acc
        for j in range(n_t):
            v_t[j] += dt * f_t[j]
            u_t[j] += dt * v_t[j]
        for r in range(n_v):
            u_v[r] += dt * v_v[r]
        if (n & 255) == 0:
            big = 0.0
            for j in range(n_t):
                big = max(big, abs(u_t[j]))
            if not big < 1.0:
                return 1
    return 0


class ExplicitModel:
    """Banded arrays of one prepared run for :func:`central_difference`."""

    def __init__(self, setup):
        if setup.contact != "hertz":
            raise ValueError("the explicit comparison implements nonlinear Hertz contact only")
        self.setup = setup
        model = setup.model
        _, bandwidth = common.step_factor(setup)
        self.mass_factor, ok = band_factor(lower_band(model.mass, bandwidth))
        if not ok:
            raise RuntimeError("track mass matrix is not positive definite")
        self.stiffness = lower_band(model.stiffness, bandwidth)
        self.damping = lower_band(model.damping, bandwidth)
        self.u_t, self.u_v, self.p_static = initial_state(setup)

    def stable_time_step(self, safety: float = 0.9) -> tuple[float, float]:
        """(safety * 2 / omega_max, omega_max [rad/s]) of (K + contact stiffness, M), the
        contact linearised at the static loads (the stiffest state the run starts in)."""
        setup = self.setup
        stiffness, mass, _, _ = full_matrices(setup)
        u_mat = contact_vectors(setup, 0.0)
        tangent = 1.5 * setup.hertz_constant ** (2.0 / 3.0) * self.p_static ** (1.0 / 3.0)
        k_full = (stiffness + u_mat @ sp.diags(tangent) @ u_mat.T).tocsc()
        omega2 = spla.eigsh(k_full, k=1, M=mass.tocsc(), which="LM",
                            return_eigenvectors=False, tol=1e-8)[0]
        omega = float(np.sqrt(omega2))
        return safety * 2.0 / omega, omega

    def run(self, dt: float, travel: float):
        """(peak contact force in the window [N], kernel seconds, n_steps)."""
        setup, model, vehicle = self.setup, self.setup.model, self.setup.vehicle
        n_steps = int(np.ceil(travel / setup.speed / dt - 1e-9))
        max_contact = np.full(vehicle.n_wheels, -np.inf)
        u_t, u_v = self.u_t.copy(), self.u_v.copy()
        start = time.perf_counter()
        status = central_difference(
            self.mass_factor, self.stiffness, self.damping, model.gravity_load,
            model.node_w_dof.astype(np.int64), model.node_theta_dof.astype(np.int64),
            float(model.element_length), float(model.phi), np.linalg.inv(vehicle.mass),
            vehicle.stiffness, vehicle.damping, vehicle.gravity_load,
            vehicle.wheel_dofs.astype(np.int64), setup.x_start.astype(float),
            float(setup.hertz_constant), float(setup.speed), float(setup.profile.x0),
            float(setup.profile.dx), setup.profile.values, u_t, u_v, float(dt), n_steps,
            float(setup.window[0]), float(setup.window[1]), max_contact)
        seconds = time.perf_counter() - start
        if status != 0:
            raise RuntimeError(f"explicit integration blew up at dt = {dt:.3e} s")
        return float(max_contact.max()), seconds, n_steps


def peak_force(result) -> float:
    return float(np.max(result.record.max_contact))


def relative_deviation(reference: np.ndarray, other: np.ndarray) -> float:
    return float(np.abs(other - reference).max() / np.abs(reference).max())


# --- main ---------------------------------------------------------------------------------------

def main(argv=None) -> dict:
    args = common.start(__doc__, "bench_kernel: SMW kernel per-step cost", argv)
    quick = args.quick
    out = {"environment": common.environment(), "quick": quick}

    track, vehicle, options, note = common.standard_case()
    out["irregularity"] = note
    setup = prepare(track, vehicle, common.SPEED, **options)
    out["case"] = {"track": "ballasted_uic60", "elements_per_bay": setup.track.elements_per_bay,
                   "vehicle": "full_car_hs", "wheels": vehicle.n_wheels, "contact": "hertz",
                   "speed_kmh": common.SPEED_KMH, "dt": setup.dt, "n_steps": setup.n_steps,
                   "track_dofs": setup.model.n_dof, "track_length_m": setup.track.total_length}
    print(f"case: {setup.model.n_dof} track DOFs ({setup.track.total_length:.1f} m), "
          f"{vehicle.n_wheels} wheels, {setup.n_steps} steps of {setup.dt:.1e} s; {note}")

    # warm-up: compile / load every kernel before timing
    common.time_fast(prepare(setup.track, vehicle, common.SPEED,
                             **{**options, "travel": 20 * common.DT * common.SPEED}), repeats=1)

    # --- (a) reference vs kernel -------------------------------------------------------------
    from railsweep.kernels.reference import run_reference
    n_short = 100 if quick else 300
    load = common.LoadMonitor().start()
    short = prepare(setup.track, vehicle, common.SPEED,
                    **{**options, "travel": n_short * common.DT * common.SPEED})
    start = time.perf_counter()
    initial_state(short)
    static_seconds = time.perf_counter() - start
    start = time.perf_counter()
    reference = run_reference(short)
    reference_seconds = time.perf_counter() - start - static_seconds
    if not reference.ok:
        raise RuntimeError(f"reference run failed: {reference.reason}")
    fast_short, kernel_short, _ = common.time_fast(short, repeats=3 if quick else 5)
    fast_full, kernel_full, total_full = common.time_fast(setup, repeats=2 if quick else 3)
    ref_step = reference_seconds / short.n_steps
    short_step = kernel_short / short.n_steps
    full_step = kernel_full / setup.n_steps
    dev_force = relative_deviation(reference.record.contact_force, fast_short.record.contact_force)
    dev_rail = relative_deviation(reference.record.rail_displacement,
                                  fast_short.record.rail_displacement)
    speedup_same = ref_step / short_step
    speedup_full = ref_step / full_step
    print(f"\n(a) reference solver vs SMW kernel (reference over {short.n_steps} steps, "
          f"{short.n_steps * common.DT * common.SPEED:.2f} m)")
    common.table(
        ["solver", "steps", "seconds", "us/step", "reference / this"],
        [["reference (sparse LU every Newton iteration)", short.n_steps, reference_seconds,
          ref_step * 1e6, 1.0],
         ["SMW kernel, same steps", short.n_steps, kernel_short, short_step * 1e6, speedup_same],
         ["SMW kernel, full run", setup.n_steps, kernel_full, full_step * 1e6, speedup_full]])
    print(f"full run (drive.march) incl. static equilibrium + factorisation: {total_full:.3f} s "
          f"({(total_full - kernel_full) * 1e3:.0f} ms outside the kernel)")
    print(f"max deviation reference vs kernel (relative to the max): contact force "
          f"{dev_force:.2e}, rail displacement {dev_rail:.2e}")
    worst = min(speedup_same, speedup_full)
    print(load.stop().line())
    print(f"target kernel >= {TARGET_REFERENCE_SPEEDUP:.0f}x faster per step than the reference: "
          f"{worst:.0f}x -> {common.verdict(worst >= TARGET_REFERENCE_SPEEDUP)}")
    out["reference"] = {
        "reference_steps": short.n_steps, "reference_us_per_step": ref_step * 1e6,
        "kernel_same_steps_us_per_step": short_step * 1e6,
        "kernel_full_run_us_per_step": full_step * 1e6, "kernel_full_run_seconds": kernel_full,
        "run_fast_full_seconds": total_full, "speedup_same_steps": speedup_same,
        "speedup_full_run": speedup_full,
        "max_rel_deviation_contact_force": dev_force,
        "max_rel_deviation_rail_displacement": dev_rail,
        "target": f">= {TARGET_REFERENCE_SPEEDUP:.0f}x",
        "verdict": common.verdict(worst >= TARGET_REFERENCE_SPEEDUP), "load": load.as_dict(),
    }

    # --- (b) the floor -------------------------------------------------------------------------
    factor, bandwidth = common.step_factor(setup)
    rhs = setup.model.gravity_load.copy()
    repeated_band_solves(factor, rhs, 10)
    repeated_copies(rhs, 10)
    floor_times, copy_times, kernel_times, pair_ratios = [], [], [], []
    load = common.LoadMonitor().start()
    # kernel and floor alternate, so both see the same machine state (this machine's speed
    # drifts by 20 % over minutes even when idle); the verdict uses the median pair ratio
    for _ in range(3 if quick else 5):
        _, kernel_seconds, _ = common.time_fast(setup, repeats=1)
        kernel_times.append(kernel_seconds)
        start = time.perf_counter()
        repeated_band_solves(factor, rhs, setup.n_steps)
        floor_times.append(time.perf_counter() - start)
        pair_ratios.append(kernel_times[-1] / floor_times[-1])
        start = time.perf_counter()
        repeated_copies(rhs, setup.n_steps)
        copy_times.append(time.perf_counter() - start)
    floor_step = min(floor_times) / setup.n_steps
    copy_step = min(copy_times) / setup.n_steps
    kernel_step_b = min(kernel_times) / setup.n_steps
    ratio = float(np.median(pair_ratios))
    load.stop()
    print(f"\n(b) floor: one band_solve per step with the same K0 factor "
          f"({setup.model.n_dof} x {bandwidth + 1} band), {setup.n_steps} solves in one njit loop")
    common.table(["", "us/step (best)", "kernel / this (best)"],
                 [["bare band_solve (+ rhs copy)", floor_step * 1e6, kernel_step_b / floor_step],
                  ["  of which rhs copy", copy_step * 1e6, ""],
                  ["SMW kernel, full run", kernel_step_b * 1e6, 1.0]])
    print(f"kernel / floor in {len(pair_ratios)} alternating pairs: "
          + ", ".join(f"{r:.2f}" for r in pair_ratios))
    print(f"target kernel per step <= {TARGET_FLOOR_RATIO:.0f}x the bare banded solve: "
          f"median {ratio:.2f}x -> {common.verdict(ratio <= TARGET_FLOOR_RATIO)}")
    print(load.line())
    out["floor"] = {"band_solve_us_per_step": floor_step * 1e6,
                    "rhs_copy_us_per_step": copy_step * 1e6, "bandwidth": bandwidth,
                    "kernel_us_per_step": kernel_step_b * 1e6, "kernel_over_floor": ratio,
                    "pair_ratios": pair_ratios,
                    "target": f"<= {TARGET_FLOOR_RATIO:.0f}x",
                    "verdict": common.verdict(ratio <= TARGET_FLOOR_RATIO),
                    "load": load.as_dict()}

    # --- (c) explicit central difference at equal accuracy -------------------------------------
    if quick:
        eval_length, run_in, fine_div, ladder = 10.0, 5.0, 4, (4e-4, 2e-4, 1e-4, 5e-5)
    else:
        eval_length, run_in, fine_div, ladder = (common.EVALUATION_LENGTH, 20.0, 8,
                                                 (4e-4, 2e-4, 1e-4, 5e-5, 2.5e-5))
    track_c, vehicle_c, options_c, _ = common.standard_case(eval_length, run_in)
    base = prepare(track_c, vehicle_c, common.SPEED, **options_c)
    travel = base.n_steps * base.dt * base.speed
    fine_dt = common.DT / fine_div

    def smw_at(dt):
        s = prepare(base.track, vehicle_c, common.SPEED, **{**options_c, "dt": dt})
        result, seconds, _ = common.time_fast(s, repeats=1)
        return peak_force(result), seconds, s.n_steps

    print(f"\n(c) explicit central difference vs SMW at equal peak-force accuracy "
          f"({eval_length:.0f} m window, {base.track.total_length:.1f} m track, "
          f"reference: SMW at dt = {fine_dt:.2e} s)")
    load = common.LoadMonitor().start()
    peak_ref, ref_seconds, ref_steps = smw_at(fine_dt)
    rows, ladder_out = [], []
    for dt in ladder:
        peak, seconds, steps = smw_at(dt)
        err = abs(peak - peak_ref) / peak_ref
        rows.append(["SMW Newmark", dt, steps, seconds, seconds / steps * 1e6, peak / 1e3, err])
        ladder_out.append({"method": "smw", "dt": dt, "n_steps": steps, "seconds": seconds,
                           "peak_kN": peak / 1e3, "peak_error": err})
    explicit = ExplicitModel(base)
    dt_stable, omega_max = explicit.stable_time_step()
    explicit.run(dt_stable, 50 * dt_stable * base.speed)        # compile
    for factor_dt in (1.0, 0.5):
        dt = dt_stable * factor_dt
        peak, seconds, steps = explicit.run(dt, travel)
        err = abs(peak - peak_ref) / peak_ref
        label = "explicit CD (0.9 x limit)" if factor_dt == 1.0 else "explicit CD (0.45 x limit)"
        rows.append([label, dt, steps, seconds, seconds / steps * 1e6, peak / 1e3, err])
        ladder_out.append({"method": "explicit", "dt": dt, "n_steps": steps, "seconds": seconds,
                           "peak_kN": peak / 1e3, "peak_error": err})
        if quick:
            break
    print(f"omega_max of (K + contact, M) = {omega_max:.4e} rad/s "
          f"(f = {omega_max / 2 / np.pi:.4g} Hz): explicit dt = 0.9 * 2 / omega_max = "
          f"{dt_stable:.3e} s; reference peak {peak_ref / 1e3:.3f} kN")
    common.table(["method", "dt [s]", "steps", "seconds", "us/step", "peak [kN]", "peak error"],
                 rows)

    def cheapest(method):
        ok = [r for r in ladder_out if r["method"] == method and r["peak_error"] <= PEAK_TOLERANCE]
        return min(ok, key=lambda r: r["seconds"]) if ok else None

    best_smw, best_explicit = cheapest("smw"), cheapest("explicit")
    if best_smw and best_explicit:
        cost_ratio = best_explicit["seconds"] / best_smw["seconds"]
        print(f"cost to reach {PEAK_TOLERANCE:.0%} peak error: SMW {best_smw['seconds']:.2f} s "
              f"(dt {best_smw['dt']:.1e}), explicit {best_explicit['seconds']:.2f} s "
              f"(dt {best_explicit['dt']:.2e}): explicit / SMW = {cost_ratio:.1f}")
    else:
        cost_ratio = float("nan")
        print(f"one method did not reach {PEAK_TOLERANCE:.0%} on its ladder")
    print(load.stop().line())
    out["explicit"] = {"evaluation_length_m": eval_length, "reference_dt": fine_dt,
                       "reference_peak_kN": peak_ref / 1e3, "reference_seconds": ref_seconds,
                       "reference_steps": ref_steps, "omega_max_rad_s": omega_max,
                       "explicit_dt": dt_stable, "runs": ladder_out,
                       "cost_to_1pct": {"smw": best_smw, "explicit": best_explicit,
                                        "explicit_over_smw": cost_ratio},
                       "load": load.as_dict()}
    common.write_results("kernel", out)
    return out


if __name__ == "__main__":
    main()
