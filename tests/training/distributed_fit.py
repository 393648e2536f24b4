"""Run by tests/training/test_distributed.py under `accelerate launch` (and directly): the toy fit, weights saved.

python distributed_fit.py OUT.safetensors CHECKPOINT_DIR [GRAD_ACCUM [STOP_AFTER]]
"""

import logging
import os
import sys

import torch
from safetensors.torch import save_file

from kw.training.config import LoopConfig
from kw.training.loop import fit


class Toy(torch.utils.data.Dataset):
    def __init__(self):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(32, 4, generator=g)
        self.y = self.x @ torch.tensor([1.0, -2.0, 0.5, 3.0])

    def __len__(self):
        return 32

    def __getitem__(self, i):
        return {"x": self.x[i], "y": self.y[i]}


def loss(model, batch):
    return torch.nn.functional.mse_loss(model(batch["x"]).squeeze(1), batch["y"])


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)  # the loop's DeepSpeed line, on stderr
    out, ckpt = sys.argv[1], sys.argv[2]
    grad_accum = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    stop_after = int(sys.argv[4]) if len(sys.argv) > 4 else None
    torch.manual_seed(0)
    model = torch.nn.Linear(4, 1)
    cfg = LoopConfig(steps=10, batch_size=8, grad_accum=grad_accum, lr=1e-2, checkpoint_every=5, log_every=1)
    result = fit(model, loss, Toy(), cfg, ckpt, "fp", stop_after=stop_after)
    if int(os.environ.get("RANK", "0")) == 0:
        unwrapped = getattr(model, "module", model)
        save_file({k: v.detach().contiguous() for k, v in unwrapped.state_dict().items()}, out)
        print(f"resumed_from={result.resumed_from} steps={result.steps}")
