"""The version of the kernels' numbers: ``NUMERICS_VERSION``, which a study's store records as
its ``kernel_version`` (``railsweep.pipeline.study.kernel_version``) and across which it refuses
to resume or grow (its results would mix two codes' numbers).

Bump it in the same commit as any change that moves a result (physics, numerics, a default,
what a summary is reduced from), and regenerate the reference study
(``.venv/bin/python tests/data/reference_study/make_reference.py``), which records the version
it was made with: ``tests/test_reference_study.py`` fails when a fresh run of the same version
differs from the stored summaries beyond what another CPU's rounding explains, and when the
stored summaries were made with another version. A refactor, a docstring or a comment leaves it
as it is, and a store's resume goes on. (Numba's kernel cache is keyed separately, on the
source files themselves: :mod:`railsweep.kernels.cache`.) Importable without NumPy.
"""

# 2026.12.23: every summary reduced from every time step (before: the recorded rows only when
# a study kept no histories; low-passed contact force, rail moment and foot stress, suspension
# force and body acceleration moved)
# 2026.12.23.2: the contact force's peak inside each step (a flat's re-contact cusp), the default
# integrator HHT-alpha (alpha = -0.1), the two-rail wheelset's unsprung mass per contact (dt)
# 2026.12.24: the beam element's stiffness from the shape functions' exact derivatives (a central
# difference left 6e-12 / 1.6e-11 of the largest entry, EB / Timoshenko); results move by about
# 1e-10 of their scale, body accelerations (small differences of large forces) by 1e-6
# 2026.12.24.2: a study without [model] moving_window runs on the moving window where its error
# bound holds (uniform track, no wheel flat), as simulate_batch without the option
# 2026.12.24.3: flange contact in the lateral run (on by default; moves the lateral results of runs
# whose wheels pass the flangeway clearance; the vertical numbers do not move)
# 2026.12.24.4: the lateral summaries' estimated maxima (derailment_quotient_p9985,
# track_shifting_force_p9985 and its ratio) from the 2 m means sampled every 0.5 m of track, the
# larger magnitude of their 0.15 % and 99.85 % values (before: the 99.85 % value of |mean| over
# every step); Q's 99.85 % value and every maximum do not move; new: the frame and body lateral
# accelerations band-passed 0.4-10 Hz, their 0.15 % / 99.85 % value and r.m.s.; the flange's normal force
# takes |Y_f| cot(flange_angle) off the tread's load (moves the lateral results of the steps
# with flange contact and after them; runs that never reach the flanges do not move)
# 2026.12.24.5: the lateral run integrates with the vertical run's HHT-alpha (before: Newmark's
# average acceleration whatever the vertical run's integrator); moves every lateral result of a
# run whose integrator is hht (the default), by about 1e-3 of its peak; the vertical numbers do
# not move
# 2026.12.24.6: the lateral run's contact reads the Timoshenko rail's cross-section rotation, with
# the clamped element's, where it read the slope dN/dx u (which jumps at every node by the adjacent
# elements' shear strains); moves the lateral results of Timoshenko tracks (the default) by about
# 1e-4 of their peak; Euler-Bernoulli ones only by the clamped element's rotation, the vertical
# numbers not at all (the flexible-track critical speed reads the same rotation: 4e-9 of it); and a
# study's lateral run takes the vertical run's moving-window choice
# (lateral_window, whose tolerance now bounds its error: moves the lateral results of studies
# whose lateral window is shorter than their track, within that tolerance); new lateral summaries:
# the sum-Y instability criterion (sliding r.m.s. over 100 m, f0 +/- 2 Hz) and its ratio
# 2026.12.25.1: the lateral run's wheel loads carry each wheelset's roll load transfer, +/- (r0 / 2b)
# sum Y of the last step (lateral_run.transferred_loads; LateralOptions.load_transfer, on by
# default): moves every lateral result of a run with lateral forces (Q, Y/Q and Q's 99.85 % value
# by the transfer itself, Y through the creep coefficients and saturation limits at the new loads);
# the vertical numbers and the linear critical speeds do not move
# 2026.12.25.2: two-way coupling stops once the lateral run's load transfer repeats the one its
# vertical run carried (to coupling.TOLERANCE), not once the vertical run's Q repeats, a pass
# earlier: moves the results of two-way coupled runs within that tolerance (their last pass is
# the one before); one-way runs and the vertical numbers do not move
# 2026.12.25.3: the zero-phase Butterworth filters and Welch's estimate are kernels.filters' own
# (scipy.signal's design, recursion and estimate, written out; the import of scipy.signal cost a
# third of a user's one run): moves what is filtered or estimated (the low-passed contact force
# and its maximum, the contact-force spectrum, the lateral 20 Hz / band-passed summaries) within
# rounding of the filter's sections, about eps / (1 - |p|)^2 of their size (1e-13 for the 100 Hz
# low pass at 20 kHz, up to 1e-8 for the 0.1-0.4 Hz band edges at 20 kHz); the kernels' own
# histories do not move
NUMERICS_VERSION = "2026.12.25.3"
