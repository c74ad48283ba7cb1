"""GR00T-N1.7's forward per batch size, through LeRobot's own processors and model (backbones/groot.py): LeRobot's
GR00T preprocessor (pack, Qwen3-VL's image processor and chat template), the backbone forward with a hook on one
language layer (what cache-hidden and the heads read), and a whole action chunk (the backbone and the DiT's
flow-matching steps: what the rollout runs a replan), each in milliseconds, for a batch of LIBERO observations
(two 256 px cameras, the 8-d state, a 9-word instruction).

    .venv/bin/python benchmarks/groot_bench.py --checkpoint DIR          # a checkpoint folder (the tiny one)
    .venv/bin/python benchmarks/groot_bench.py --full-size               # random-init at the real sizes (3.1B),
                                                                         # bf16 on a GPU, fp32 on the CPU
    .venv/bin/python benchmarks/groot_bench.py --batch-sizes 1,2,4,8,16,32,64 --repeats 5

Printed per batch size: the three times and a row's share of the chunk, then the process's peak memory.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from rollout_bench import peak_memory  # noqa: E402

TASK = "put the black bowl between the plate and the ramekin on the plate"


def full_size_checkpoint(folder: Path, device: str):
    """A folder the processors read (config, sidecars, the Qwen3-VL files) and the random-init model in memory."""
    import json

    from premover_data.backbones import groot

    model = groot.random_init_model(folder / groot.BACKBONE_FOLDER, None, device=device)
    model.config.save_pretrained(folder)
    for name, content in (("processor_config.json", groot.processor_config()),
                          ("statistics.json", groot.statistics()), ("embodiment_id.json", {groot.EMBODIMENT: 0})):
        (folder / name).write_text(json.dumps(content))
    return model


def timed(fn, repeats: int, sync) -> float:
    fn()  # warm-up
    sync()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    sync()
    return (time.perf_counter() - start) / repeats * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="a GR00T-N1.7 checkpoint folder (default: --full-size)")
    parser.add_argument("--full-size", action="store_true", help="random-init at the real sizes")
    parser.add_argument("--batch-sizes", default="1,2", help="comma-separated batch sizes")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--layer", type=int, default=None, help="the hooked layer (default: the middle one)")
    args = parser.parse_args()

    import torch

    from premover_data.backbones import groot

    device = "cuda" if torch.cuda.is_available() else "cpu"
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    work = Path(tempfile.mkdtemp(prefix="groot-bench-"))
    if args.full_size or args.checkpoint is None:
        model, checkpoint, what = full_size_checkpoint(work, device), work, "full-size random-init"
    else:
        model, checkpoint, what = groot.load_model(args.checkpoint, device), args.checkpoint, "checkpoint"
    dtype = torch.bfloat16 if device == "cuda" else torch.float32
    model = model.to(dtype)
    pre, _ = groot.processors(checkpoint, device)
    facts = groot.facts(checkpoint)
    layer = facts.depth // 2 if args.layer is None else args.layer
    print(f"GR00T-N1.7 {what}, {sum(p.numel() for p in model.parameters()) / 1e6:.0f}M parameters, "
          f"{str(dtype).split('.')[-1]} on {device}, layer {layer} of {facts.depth}")
    for n in (int(x) for x in args.batch_sizes.split(",")):
        gen = torch.Generator().manual_seed(n)
        obs = {f"observation.images.{c}": torch.rand(n, 3, 256, 256, generator=gen) for c in facts.cameras}
        obs |= {"observation.state": torch.randn(n, 8, generator=gen), "task": [TASK] * n}
        preprocess = timed(lambda: pre(dict(obs)), args.repeats, sync)
        batch = pre(dict(obs))
        with torch.inference_mode(), torch.autocast(device, dtype=dtype, enabled=device == "cuda"):
            backbone = timed(lambda: groot.layer_states(model, batch, [layer]), args.repeats, sync)
            inputs = groot.model_inputs(batch)
            chunk = timed(lambda: model.get_action(inputs), args.repeats, sync)
        print(f"batch {n:>3}  preprocess {preprocess:8.1f} ms  backbone with the layer hook {backbone:8.1f} ms  "
              f"action chunk {chunk:8.1f} ms  a row {chunk / n:7.1f} ms")
    print(peak_memory(device))


if __name__ == "__main__":
    main()
