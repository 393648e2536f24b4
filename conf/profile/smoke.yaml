# @package _global_
# smoke: seconds, for tests and CI. Same code path as tiny and full, at toy sizes.
profile: smoke
simulate:
  backend: procedural
  train_tasks: 3
  eval_tasks: 1
  demos_per_task: 3
  eval_demos_per_task: 3
  image_size: 64
prepare:
  height: 32
  width: 32
