# Nominal model parameters of the Swinging Blind Juggler (the robot's CAD values).
# Flat mapping name: value, SI units. Every key is required; unknown keys are rejected.
# Values: the paper's identified parameters are not published, so these were chosen to agree
# with what it does report (theta = 0.36 phi; 64 impacts in 60 s at 20 deg; the paddle
# perpendicular to the ball's velocity at impact), with masses plausible for an aluminium
# pendulum carrying a linear motor; d2 is tuned so that the half-period at 20 deg is 0.9375 s,
# c_d for about 1.6 % amplitude loss a period.
# Identification writes files of this same format (sbj_model.save_params).

g: 9.8                          # m/s^2, gravitational acceleration
c: 0.36                         # -, four-bar ratio theta = c * phi (paper eq. 1)
l1: 0.90                        # m, pivot to the joint P
m1: 2.0                         # kg, K1: both side links with their bearing blocks
lc1: 0.5625                     # m, pivot to the COM of K1
I1: 0.1771875                   # kg m^2, inertia of K1 about its COM
m2: 2.0                         # kg, K2: lower link and motor stator
d2: -0.13978926874570347        # m, COM of K2 along n from P (negative: below P)
I2: 0.026666666666666672        # kg m^2, inertia of K2 about its COM
m3: 1.0                         # kg, K3: paddle, slider and carriage
z0: 0.12                        # m, COM of K3 along n from P at z_p = 0
I3: 0.010                       # kg m^2, inertia of K3 about its COM
c_d: 0.05539398666282431        # N m s/rad, viscous damping of the pendulum joint
e_z: 0.70                       # -, coefficient of restitution ball/paddle
z_p_impact: 0.10                # m, paddle position at the nominal impact (z_p,i)
tau: 0.05                       # s, half-duration of the striking motion
u_max: 20.0                     # m/s^2, paddle acceleration limit (paper eq. 8)
z_p_min: 0.0                    # m, lower end of the paddle stroke (paper eq. 9)
z_p_max: 0.18                   # m, upper end of the paddle stroke (paper eq. 9)
v_max: 3.0                      # m/s, paddle speed limit used by the limiter
kappa: 0.09                     # 1/m, paddle curvature, surface y = kappa x^2
paddle_radius: 0.15             # m, paddle radius
