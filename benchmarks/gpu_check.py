"""The GPU path in one command, with one JSON file of what it found.

    python benchmarks/gpu_check.py                         # on a machine with a GPU (~15 minutes)
    python benchmarks/gpu_check.py --device cpu --quick    # here, so the script is known to work (< 3 minutes)

It runs, in order: the gpu-marked tests (``pytest -m gpu``: CUDA against CPU, eager and planned
steps, the counter draws' bits, CUDA graph replays against eager steps); ``train_throughput``
on the device for newsvendor and DMC in fp32, TF32 (CUDA only) and bf16, with each row's
fraction of the GEMM-only ceiling and, on CUDA, the captured step against the eager one; and a
``--time-budget 4m`` newsvendor training run followed by ``aac eval --ensemble`` on it. Each part
is recorded even when another fails; the exit code is 1 when any part failed.
"""
from __future__ import annotations

import argparse
import json
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def gpu_tests() -> dict:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-m", "gpu", "-p", "no:cacheprovider",
                        str(ROOT / "tests")], capture_output=True, text=True, cwd=ROOT)
    summary = (r.stdout.strip().splitlines() or [""])[-1]
    counts = {k: int(v) for v, k in re.findall(r"(\d+) (passed|failed|skipped|error|deselected)", summary)}
    return {"ok": r.returncode in (0, 5) and not counts.get("failed") and not counts.get("error"),
            "summary": summary, **counts, "seconds": round(time.monotonic() - t0, 1),
            **({"output": r.stdout[-3000:]} if r.returncode not in (0, 5) else {})}


def throughput(device: str, quick: bool) -> dict:
    from train_throughput import cpu_flags, measure
    shapes = ["newsvendor"] if quick else ["newsvendor", "dmc"]
    precisions = ["fp32", "tf32", "bf16"] if device.startswith("cuda") else ["fp32", "bf16"]
    skipped, flags = {}, cpu_flags()
    if quick and not device.startswith("cuda") and not any(flags.values()):
        # 3 emulated bf16 AAC steps took ~4 minutes on a 2-core AMD EPYC: too long for a smoke test
        precisions.remove("bf16")
        skipped["bf16"] = ("this CPU has no bf16 matmul units (AMX, avx512_bf16): torch emulates them, "
                           "~90x slower than fp32; without --quick it is measured")
    rows, errors = [], []
    for shape in shapes:
        try:
            rows += list(measure([shape], precisions, 3 if quick else 20, 0, device))
        except Exception as exc:  # noqa: BLE001  (a missing plugin, an OOM: recorded, the rest goes on)
            errors.append(f"{shape}: {type(exc).__name__}: {exc}")
    return {"ok": not errors, "rows": rows, "errors": errors, "skipped": skipped, **flags}


def train_and_eval(device: str, quick: bool) -> dict:
    aac = [sys.executable, "-m", "aactool.cli"]
    budget = "20s" if quick else "4m"
    small = ["--population", "4", "--set", "warmup_steps=400", "--set", "epoch_steps=20", "--set", "hidden=64",
             "--set", "eval_episodes=2"] if quick else []
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        t0 = time.monotonic()
        r = subprocess.run([*aac, "train", "--domain", "newsvendor", "--anchor", "none", "--time-budget", budget, "--device", device,
                            "--run-dir", str(run), "-q", *small], capture_output=True, text=True)
        wall = time.monotonic() - t0
        if r.returncode != 0:
            return {"ok": False, "stage": "train", "stderr": r.stderr[-3000:]}
        metrics = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        e = subprocess.run([*aac, "eval", str(run), "--ensemble", "--episodes", "10", "--json"],
                           capture_output=True, text=True)
        if e.returncode != 0:
            return {"ok": False, "stage": "eval", "stderr": e.stderr[-3000:]}
        res = json.loads(e.stdout)
    return {"ok": True, "time_budget": budget, "wall_seconds": round(wall, 1), "epochs": len(metrics),
            "steps": metrics[-1]["steps"] if metrics else 0,
            "best_fitness": metrics[-1]["fitness/best"] if metrics else None,
            "ensemble_mean": res["mean"], "ensemble_std": res["std"], "episodes": res["episodes"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--quick", action="store_true", help="newsvendor only, 3 steps, a 20 s run (a smoke test)")
    ap.add_argument("--out", default="gpu_check.json")
    args = ap.parse_args()
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print(f"--device {args.device}: no CUDA device here (torch {torch.__version__}); "
              "use --device cpu --quick to check the script", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    report = {"device": args.device, "quick": args.quick, "torch": torch.__version__, "python": platform.python_version(),
              "gpu": torch.cuda.get_device_name(0) if args.device.startswith("cuda") else None,
              "threads": torch.get_num_threads()}
    for name, part in (("gpu_tests", gpu_tests), ("throughput", lambda: throughput(args.device, args.quick)),
                       ("train_eval", lambda: train_and_eval(args.device, args.quick))):
        t = time.monotonic()
        report[name] = part()
        print(f"{name}: {'ok' if report[name]['ok'] else 'FAILED'} ({time.monotonic() - t:.0f} s)", flush=True)
    report["seconds"] = round(time.monotonic() - t0, 1)
    Path(args.out).write_text(json.dumps(report, indent=1))
    for row in report["throughput"]["rows"]:
        graphs = f", {row['graphs_speedup']}x eager" if "graphs_speedup" in row else ""
        print(f"  {row['shape']:>10} {row['precision']:>4}: {row['train_steps_per_s']:.3g} steps/s{graphs}, "
              f"{row['fraction_of_gemm_floor']:.0%} of the GEMM-only ceiling (target {row['target_fraction']:.0%})")
    for precision, why in report["throughput"].get("skipped", {}).items():
        print(f"  {precision}: not measured ({why})")
    print(f"wrote {args.out} ({report['seconds']:.0f} s)")
    return 0 if all(report[k]["ok"] for k in ("gpu_tests", "throughput", "train_eval")) else 1


if __name__ == "__main__":
    sys.exit(main())
