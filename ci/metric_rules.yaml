# CI metric regression rules for the smoke profile (kw check-metrics). First matching pattern wins.
# direction: higher | lower is better, or equal; tolerance: absolute. Timings are never checked (noisy machines).
rules:
  - {metric: "time_*", direction: equal, tolerance: .inf}
  - {metric: "*/time_*", direction: equal, tolerance: .inf}
  - {metric: "episodes", direction: equal, tolerance: 0}
  - {metric: "keyframes", direction: equal, tolerance: 0}
  - {metric: "*judge_gt_*", direction: higher, tolerance: 0}
  - {metric: "*psnr", direction: higher, tolerance: 0.5}
  - {metric: "*ssim", direction: higher, tolerance: 0.02}
  - {metric: "*accuracy", direction: higher, tolerance: 0.26}  # smoke rolls out 4 episodes: one verdict = 0.25
  - {metric: "*gap_rmse", direction: lower, tolerance: 1.0}
  - {metric: "*state_change", direction: equal, tolerance: 1.0e-6}
