# CTRA action tokens (paper §4.1, App. B.4): frame period, control vocabulary, label inference.
# Mirrors arma.kinematics.config (tests/test_action_inference.py keeps the two equal).
dt: 0.1                      # s; must match the scenes' frame period

vocab:                       # joint grid, d_a = n_acc * n_yaw = 825 tokens; 0 is always a bin
  n_acc: 25
  n_yaw: 33
  acc_range: [-6.0, 6.0]     # m/s^2; SUMO val: p0.1 = -4.5, p99.9 = +2.6
  yaw_range: [-1.6, 1.6]     # rad/s; SUMO val vehicles (moving): p1 = -0.59, p99 = +1.17
  acc_power: 1.5             # bins at |bound| * (i / n_side)^power: 1 uniform, >1 denser near 0
  yaw_power: 2.0

inference:
  horizon: 3                 # k, frames fitted at every step
  iterations: 1              # Gauss-Newton iterations per frame (warm-started from the last frame)
  damping: 1.0e-6            # Levenberg-Marquardt diagonal
  position_weight: 10.0      # 1/m
  heading_weight: 5.0        # 1/rad
  speed_weight: 2.0          # s/m
  acc_reg: 0.02              # s^2/m, pull of accelerations towards 0
  yaw_reg: 0.02              # s/rad, pull of yaw rates towards 0
  acc_smooth: 0.02           # penalty on acceleration changes within the horizon
  yaw_smooth: 0.02           # penalty on yaw-rate changes within the horizon
  displacement_types: [2, 3] # AgentType codes (pedestrian, cyclist) whose heading/speed come from displacement
  displacement_half_window: 4  # frames each side of the smoothed displacement velocity
  min_speed: 0.5             # m/s; slower displacement gives no heading (the nearest moving one is held)
