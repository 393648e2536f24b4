# @package _global_
# tiny (the default): small models trained from scratch on the CPU in minutes, on the embedded dataset
# (robosuite demos: 202 episodes, about 10 minutes on 2 cores).
profile: tiny
simulate:
  backend: robosuite
  train_tasks: 9
  eval_tasks: 2
  demos_per_task: 18
  eval_demos_per_task: 5
  min_steps: 90
  max_steps: 400
prepare:
  height: 64
  width: 64
