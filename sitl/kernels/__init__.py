"""Compiled kernels of the SITL (numba) and the counter-based random streams they share.

- ``sitl.kernels.streams``: counter-based random numbers in plain integer arithmetic, the
  navigation draws (4.2)-(4.5); plain Python, used by sitl.navigation and sitl.imu in CPython
  and compiled into the kernels (the same numbers on both paths). No numba here.
- ``sitl.kernels.elementary``: the logarithm, sine and cosine of sitl.imu's noise and vibration
  (and the estimation errors' arctangent) in plain IEEE arithmetic and fixed tables (the same
  doubles in CPython, numpy and numba; vectorisable).
- ``sitl.kernels.trace``: the campaign statistics sample by sample (plain Python, compiled).
- ``sitl.kernels.quantiles``: numpy.percentile's linear percentiles to the bit (an order
  statistic by a histogram of bit patterns and a quickselect), for the estimator blocks'
  estimation columns (plain functions on numpy arrays, compiled).
- ``sitl.kernels.estimator_lane``: the reference runner's ``--nav estimator`` sensing (sitl.imu's
  IMU and fcu.math.estimator's update policy) as plain functions on tuples, for the kernels.
- ``sitl.kernels.compiled``: imports numba, registers the shared scalar functions
  (fcu.math.kernels, sitl.plant.rk4_step, the streams, sitl.imu, the estimator) with
  ``register_jitable`` and builds the lane-by-lane loop: the single vehicle (with its
  history) and the reference the blocks below are tested against. Import it only where the
  kernels are wanted: importing numba costs about 0.3 s.
- ``sitl.kernels.borrow``: ``borrow``, an array's view without numba's reference count (no
  atomic increments and decrements where the blocks pass their rows around), and ``keep``,
  which holds the owner alive to the end of the kernel.
- ``sitl.kernels.blocks``: the navigation lanes (no estimator) flown in blocks, time outer and
  lanes inner, each stage a loop over lanes of the same scalar functions, vectorised by LLVM
  (SIMD), with the calls (atan2, sine, cosine) and rare paths in short scalar passes.
- ``sitl.kernels.estimator_blocks``: the estimator lanes flown in blocks the same way: the IMU
  and the estimator's common path (the magnetometer's steps too) vectorised across lanes,
  its libm calls and the rest of the estimator's update in scalar passes, the stand in the
  block too.
- ``sitl.kernels.ticks``: the controller updates of a single-vehicle kernel run, recomputed
  compiled, from which sitl.kernel_run rebuilds the reference runner's result.
- ``sitl.kernels.imu_compiled``: ``CompiledImu``, sitl.imu.Imu with its sample compiled (the
  lockstep plant's IMU, sitl.bridge).
- ``sitl.kernels.start``: numba's one-time import and CPU-target set-up made cheaper (the
  collector paused, numba's BLAS probe answered without importing scipy.linalg); no numba
  import of its own.
"""
