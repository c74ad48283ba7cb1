"""Training throughput of the heads reading the cache through memory maps (with and without the read-ahead thread),
against the same loop on tensors already in memory on the device, in one run.

    .venv/bin/python benchmarks/heads_bench.py [--hidden data/hidden --frames data/frames --device auto]

Target: memory-mapped with read-ahead >= 0.8x in-memory.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hidden", type=Path, default=Path("data/hidden"))
    parser.add_argument("--frames", type=Path, default=Path("data/frames"))
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--device", default="auto")
    args = parser.parse_args()

    import numpy as np
    import torch

    from premover_data.artifacts.frames import Frames
    from premover_data.artifacts.hidden import HiddenCache
    from premover_data.heads.model import HeadsConfig, PremoverHeads
    from premover_data.executors.devices import pick_device

    samples = HiddenCache(args.hidden).samples("train", Frames(args.frames))
    device = pick_device(args.device)
    order = np.random.default_rng(0).permutation(len(samples))

    def loop(batches) -> float:
        torch.manual_seed(0)
        model = PremoverHeads(HeadsConfig(width=samples.width)).to(device)
        optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4)
        start, n = time.perf_counter(), 0
        for batch in batches:
            p, r = model(batch["h_img"], batch["h_lang"], batch["lang_mask"], views=len(samples.views))
            loss = model.loss(p, r, batch["masks"], batch["labels"])["loss"]
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            optimizer.step()
            n += len(r)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        return n / (time.perf_counter() - start)

    in_memory = list(samples.batches(args.batch_size, order, device=device, read_ahead=0))
    memory = loop(in_memory)
    plain = loop(samples.batches(args.batch_size, order, device=device, read_ahead=0))
    ahead = loop(samples.batches(args.batch_size, order, device=device))
    print(f"{len(samples)} training pairs, width {samples.width}, batch {args.batch_size}, {device}")
    print(f"in memory                  {memory:8.1f} samples/s")
    print(f"memory-mapped              {plain:8.1f} samples/s   {plain / memory:.2f}x in memory")
    print(f"memory-mapped, read-ahead  {ahead:8.1f} samples/s   {ahead / memory:.2f}x in memory (target >= 0.8x)")


if __name__ == "__main__":
    main()
