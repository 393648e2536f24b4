# CI metric regression rules for the smoke profile (kw check-metrics). First matching pattern wins.
# direction: higher | lower is better, or equal; tolerance: absolute and finite; range: the values a metric can
# take. Every rule must be able to fail at the committed baseline (a rule that cannot is reported `unfailable` and
# fails the check). Timings are never checked (noisy machines): they are listed under `ignore`.
ignore: ["time_*", "*/time_*", "time_share_*"]
rules:
  - {metric: "episodes", direction: equal, tolerance: 0}
  - {metric: "keyframes", direction: equal, tolerance: 0}
  - {metric: "*judge_gt_*", direction: higher, tolerance: 0, range: [0, 1]}
  - {metric: "*first_frame_psnr", direction: higher, tolerance: 0.5, range: [0, 100]}
  - {metric: "*psnr", direction: higher, tolerance: 0.5, range: [0, 100]}
  - {metric: "*ssim", direction: higher, tolerance: 0.02, range: [-1, 1]}
  # The smoke models train for a few steps, so their accuracies sit at 0 (the vae row's random VAE too), where "must not fall" guards nothing:
  # they must stay where they are (one verdict of 5 episodes = 0.2). Whether the models learn is guarded by
  # tests/generator/test_learning.py in `make test`, and by the tiny run's committed metrics.
  - {metric: "keyworld/*accuracy", direction: equal, tolerance: 0.26, range: [0, 1]}
  - {metric: "vae/*accuracy", direction: equal, tolerance: 0.26, range: [0, 1]}
  - {metric: "static/*accuracy", direction: equal, tolerance: 0, range: [0, 1]}  # nothing moves: always 0
  # The lookup rows use no generator; FILM (6 smoke steps) fills them, so a verdict may flip: stay within one.
  - {metric: "retrieval/*accuracy", direction: equal, tolerance: 0.26, range: [0, 1]}
  - {metric: "task_mean/*accuracy", direction: equal, tolerance: 0.26, range: [0, 1]}
  - {metric: "*accuracy", direction: higher, tolerance: 0.26, range: [0, 1]}
  - {metric: "*gap_rmse", direction: lower, tolerance: 1.0, range: [0, 80]}
  - {metric: "*state_change", direction: equal, tolerance: 1.0e-6}
