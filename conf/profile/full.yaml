# @package _global_
# full: the paper's scale on GPUs (CogVideoX1.5-5B-I2V at 768x1360). Point prepare at real LIBERO files or
# the simulator's output; models load from local weight directories (later stages).
profile: full
simulate:
  train_tasks: 90
  eval_tasks: 10
  demos_per_task: 50
prepare:
  height: 768
  width: 1360
