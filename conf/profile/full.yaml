# @package _global_
# full: the paper's scale on GPUs (CogVideoX1.5-5B-I2V at 768x1360). Point prepare at real LIBERO files or
# the simulator's output; models load from local weight directories (later stages).
profile: full
simulate:
  backend: robosuite
  train_tasks: 27
  eval_tasks: 9
  demos_per_task: 50
  eval_demos_per_task: 20
  min_steps: 90
  max_steps: 400
  workers: 16
prepare:
  height: 768
  width: 1360
