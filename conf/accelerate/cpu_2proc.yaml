# accelerate launch --config_file conf/accelerate/cpu_2proc.yaml stages/<stage>.py ...  (2 CPU processes, gloo)
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_CPU
mixed_precision: "no"
machine_rank: 0
num_machines: 1
num_processes: 2
use_cpu: true
