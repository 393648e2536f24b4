# accelerate launch --config_file conf/accelerate/deepspeed_zero2.yaml stages/train_generator.py ...
# DeepSpeed ZeRO-2 for fine-tuning CogVideoX1.5-5B-I2V (as CogVideoX's SFT recipe): optimizer states and gradients
# sharded across GPUs, bf16. 8 GPUs x 1 clip each (paper: 8x A800 40GB, batch 1 per GPU). `pip install -e .[distributed]`.
# The micro-batch, accumulation, global batch and clipping DeepSpeed uses are filled from the stage's loop config
# (kw.training.loop.configure_deepspeed: micro = loop.batch_size / (loop.grad_accum x processes)); a different
# value here is overridden with a warning.
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  gradient_accumulation_steps: 1
  gradient_clipping: 1.0
  offload_optimizer_device: none
  offload_param_device: none
  zero3_init_flag: false
  zero_stage: 2
mixed_precision: bf16
machine_rank: 0
main_training_function: main
num_machines: 1
num_processes: 8
rdzv_backend: static
same_network: true
use_cpu: false
