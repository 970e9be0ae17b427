# The thesis vehicle (Table 7.1 and section 7.4).
# The thesis gives only the inertia eigenvalues (0.015 and 0.025 kg m^2), the rotor force
# limit (about 5 N) and the arm (about 0.25 m). The remaining values are ours, documented here:
#  - mass 1.0 kg: "mass usually less than 1 kg" (ch. 1) for this class; hover then needs
#    2.45 N per rotor, half of Fmax, leaving symmetric torque authority;
#  - J diagonal with Jxx = Jyy = 0.015 and Jzz = 0.025, a symmetric quad-X;
#  - km 0.016 m: yaw moment per newton of thrust, typical of 10-inch propellers.
name: thesis-quad
mass_kg: 1.0
inertia_kgm2:
  - [0.015, 0.0, 0.0]
  - [0.0, 0.015, 0.0]
  - [0.0, 0.0, 0.025]
arm_m: 0.25
fmax_n: 5.0
km_m: 0.016
kappa_max_deg: 0.7
chi_max_dps: 0.3
delta_r_nm: null   # null: deltaE/10 as in Table 7.1
# Plant-only keys (sitl): the thesis's simulator has no motor model and no aerodynamic
# effects ("No aerodynamic effects are taken into account", 7.5), so all are off here.
motor_tau_s: 0.0     # s, first-order rotor-force lag (0: none)
drag_lin_nspm: 0.0   # N s/m, translational drag (0: none)
drag_rot_nms: 0.0    # N m s, rotational drag (0: none)
