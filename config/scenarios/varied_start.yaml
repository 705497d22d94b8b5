# The paper's claim (section 6): its on-line method "is applicable even if the initial condition was changed
# at every trial". Every contact trial starts from another initial condition, drawn (seeded) before it: the
# start point on the circle within +-0.3 rad, the arm's rest posture within +-0.3 rad per joint, and the
# surface within +-2 cm of its height, which the controller is not told. The surface's nominal height is
# 2.5 cm above the bottom of the circle, so that every draw is touched (0.5 to 4.5 cm planned penetration).
name: varied_start
seed: 1
surface: {y_surface: -0.075}
varied_start: {start_angle: 0.3, posture: 0.3, surface_height: 0.02}
phases:
  - {kind: free_motion, trials: 8, min_trials: 3}
  - {kind: contact, trials: 10}
