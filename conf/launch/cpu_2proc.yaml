# Two CPU processes (gloo): the multi-process code path on any machine; tested in make test.
processes: 2
accelerate_config: conf/accelerate/cpu_2proc.yaml
