"""Numerical core of fogcompass: plain functions on arrays, SI units inside.

Conventions (the single place they are written down)
----------------------------------------------------
Frames
    Navigation frame NED (x north, y east, z down); body frame FRD (x forward,
    y right, z down).  The body-to-navigation rotation is the ZYX (yaw-pitch-roll)
    sequence ``C_b^n = Rz(heading) @ Ry(pitch) @ Rx(roll)``.
Attitude
    Heading psi clockwise from true north, pitch theta positive nose-up, roll phi
    positive right-wing-down.
Earth rate
    ``omega_ie^n = U * [cos(lat), 0, -sin(lat)]`` with
    U = 7.292115e-5 rad/s (WGS-84) = 15.04107 deg/h (the paper rounds it to
    15.0412 deg/h).  On a platform with heading psi and pitch theta the x gyro reads
    ``U cos(theta) cos(lat) cos(psi) + U sin(theta) sin(lat)`` (the paper's eq. 9
    solved for W_x).
Specific force
    An accelerometer at rest reads ``f^b = C_n^b @ [0, 0, -g]``: a level unit reads
    ``-g`` on its z (down) axis.
Units
    SI and radians inside ``fogcompass.model``.  At the edges (CLI, CSV columns, FMU
    variables) gyro rates are in deg/h, accelerations in m/s^2, angles in deg and
    noise terms in IEEE Std 952 units (ARW deg/sqrt(h), bias instability deg/h,
    RRW deg/h/sqrt(h)).  Conversions use the named constants of
    :mod:`fogcompass.model.units`, once, at the edge; never inside an algorithm.
Randomness
    An explicit seed or a :class:`numpy.random.Generator` is passed in; there is no
    global random state anywhere.  The IMU noise draws from the counter-based
    generator of :mod:`fogcompass.model.rng` (an integer seed, or one seed drawn
    from a Generator), which the native FMUs share, so a seed gives the same
    samples in the model and in both FMU builds.

Modules
-------
================  ============================================================================================
units             named unit-conversion constants and the one unit table (UNITS)
site              the paper's test setup: latitude, sample rate, settling, Sage window, requirement
signals           the signal contract: IMU and platform signal names with their units
angles            angle wrapping (the one wrap)
rng               counter-based random numbers (Philox4x64-10, ziggurat normals) shared with the native FMUs
earth             Earth rate, normal gravity, attitude matrices, ideal IMU readings
noise             per-axis FOG noise model, 3-axis IMU model, named profiles
identify          ACF/PACF, Table 1 model choice, MA(1) theta (eq. 3), AR(inf) (eq. 2)
allan             overlapping Allan deviation and the IEEE Std 952 read-offs
kalman            the paper's OKF and SWAKF (eqs. 4-8) and Sage-Husa, batch and streaming
kalman_weights    the filters as linear estimators: gains and sample weights
covariance        covariance of the FOG noise model, quadratic forms w'Cw
gls               the `best` estimator: GLS of a constant in the modelled noise
estimators        the Earth-rate estimators (raw, okf, swakf, best) behind one interface, and their registry
gyrocompass       levelling, eq. 9 and atan2 headings, estimators, sigma, 'aligned'
alignment_stream  the gyrocompass updated sample by sample (or block by block) in bounded memory
evaluation        truth-referenced Monte Carlo against the GLS bound
parallel          single-threaded worker processes for Monte Carlo work
table             table schedules: the angle of a table turning the IMU (static, positions, continuous, user)
platform          platform motion: static, turntable, sway, with a table on it
swaying           inertial-frame alignment on a swaying base (moored ship)
indexing          two-position (180 deg indexed) heading and bias estimation
rotation          turning-table gyrocompass (method indexed): recursive GLS of Earth rate, bias and table-rate
                  coupling, its dense reference, the stream the Gyrocompass FMU runs
================  ============================================================================================
"""
