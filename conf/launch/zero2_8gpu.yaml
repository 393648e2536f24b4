# The paper's set-up: 8 GPUs, DeepSpeed ZeRO-2, bf16 (the full profile's default). 4 GPUs: -S launch.processes=4.
processes: 8
accelerate_config: conf/accelerate/deepspeed_zero2.yaml
