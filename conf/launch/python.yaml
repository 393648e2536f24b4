# One process: `python stages/<stage>.py` (the default; one GPU when the machine has one).
processes: 1
