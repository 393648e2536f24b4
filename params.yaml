profile: tiny
keyframe_ratio: 0.2
simulate:
  backend: robosuite
  seed: 0
  train_tasks: 9
  eval_tasks: 2
  demos_per_task: 20
  eval_demos_per_task: 5
  image_size: 128
  min_steps: 90
  max_steps: 400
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
  train_suites:
  - libero_90
  eval_suites:
  - libero_10
  - libero_goal
  - libero_object
  - libero_spatial
  on_bad_episode: raise
  compression: 4
keyframes:
  selection: rdp
  state_keys:
  - ee_pos
  - gripper_states
  normalise_states: true
  frame_multiple: 8
  plot_episodes: 3
