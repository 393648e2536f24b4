# @package _global_
# One GPU: LoRA adapters on the frozen bf16 CogVideoX transformer instead of full fine-tuning (docs/gpu.md).
launch:
  processes: 1
train_generator:
  model:
    lora_rank: 64
