# Composed by hydra into params.yaml (`make params`; `dvc exp run -S key=value` composes it the same way).
# Every default lives here; conf/profile/<name>.yaml overrides what differs. Choose one with -S profile=smoke.
defaults:
  - _self_
  - profile: tiny

profile: base
# Share of each 81-frame episode generated as key frames (paper: 0.1 / 0.2 / 0.4; 1.0 = frame-to-frame).
keyframe_ratio: 0.2

simulate:
  backend: robosuite  # robosuite: physics, minutes (needs the `sim` extra) | procedural: drawings, seconds
  seed: 0
  train_tasks: 6
  eval_tasks: 2
  demos_per_task: 10
  eval_demos_per_task: 10
  image_size: 128
  min_steps: 110
  max_steps: 160
  workers: 2

prepare:
  frames: 81
  fps: 16
  height: 64
  width: 64
  camera: agentview_rgb
  flip: rot180
  noop_threshold: 0.0001
  min_steps: 81
  train_suites: [libero_90]
  eval_suites: [libero_10, libero_goal, libero_object, libero_spatial]
  on_bad_episode: raise
  compression: 4

keyframes:
  selection: rdp  # rdp (the paper) | uniform (the ablation)
  state_keys: [ee_pos, gripper_states]
  normalise_states: true
  frame_multiple: 8
  plot_episodes: 3
