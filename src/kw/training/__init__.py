"""The one training loop every model uses (``loop``, on accelerate), a stage's run bookkeeping (checkpoints,
fingerprint, model folders, loss logs: ``run``) and the sample datasets read from prepared splits
(``samples``). Config: ``kw.training.config``."""
