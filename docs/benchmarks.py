#!/usr/bin/env python3
"""Regenerate docs/BENCHMARKS.md: run every `nerfgrasp bench` command (and the main job) with
the release binary, and write each figure beside the command that produced it, the commit and
the machine the command itself reports. Figures are never typed in by hand, so they cannot drift
apart.

    python3 docs/benchmarks.py                  # everything (about 10 minutes on 2 cores)
    python3 docs/benchmarks.py --only render,fit
    python3 docs/benchmarks.py --pause PID      # stop a background job (SIGSTOP) while measuring

Standard-library Python only. The binary is `$CARGO_TARGET_DIR/release/nerfgrasp` (built with
`cargo build --release` first unless --no-build). Results of commands not rerun are kept from
the previous file's JSON block, so a partial run updates only what it measured.
"""

import argparse
import contextlib
import datetime
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "BENCHMARKS.md"
PEER = ROOT.parent / "shared" / "bench" / "reference_torch.py"

# name, arguments, what it measures (see docs/benchmarks-method.md for the workloads).
BENCHES = [
    ("render", ["bench", "render"], "CPU frame of the reference workload, the sparse path beside the dense one, and the fit step"),
    ("render-avx2", ["bench", "render", "--isa", "avx2"], "the same with our kernel and the PyTorch peer both held to AVX2 (`--isa avx2`): an AVX2-only machine's ratio, measured where AVX-512 is present"),
    ("kernel", ["bench", "kernel"], "the CPU decoder kernel's throughput beside sgemm on the same threads"),
    ("fit", ["bench", "fit"], "one-shot fit of one 128² view of an unseen shoe: the paper's dense fit and the default sparse fit"),
    ("grasp", ["bench", "grasp"], "grasp proposal on a 32³ grid plus the collision filter, one unseen shoe"),
    ("physics", ["bench", "physics"], "the annotation's mix of grasp trials, reference and default settings, V-HACD and carved colliders"),
    ("collider", ["bench", "collider"], "carved and V-HACD colliders of generated shoes: parts, seconds, distance to the mesh"),
    ("place", ["bench", "place"], "a pick and place: simulated seconds per wall second, core and Bevy"),
    ("groundtruth", ["bench", "groundtruth"], "ground-truth ray tracing of a generated shoe"),
    ("gpu", ["bench", "gpu"], "the render workload through the Bevy plugin's GPU pass beside the dense pass (needs an adapter)"),
    ("pretrain", ["bench", "pretrain"], "pre-training steps per second from the shipped run's checkpoint, every sample and with the occupancy grids (needs datasets/shoes)"),
    ("main", [], "the main job, `cargo run --release` (the shipped pick-and-place script)"),
]


def run(cmd, **kw):
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, **kw)


def commit():
    head = run(["git", "rev-parse", "--short=10", "HEAD"]).stdout.strip() or "unknown"
    dirty = run(["git", "status", "--porcelain", "--untracked-files=no"]).stdout.strip()
    return head + ("+dirty" if dirty else "")


def machine_of(result):
    """The machine a bench line reports (`machine`), else this host's CPU model."""
    m = result.get("machine") if isinstance(result, dict) else None
    if isinstance(m, dict):
        return f"{m.get('cpu', '?')}, {m.get('kernel', '?')} kernel, {m.get('threads', '?')} threads"
    model = "unknown CPU"
    with contextlib.suppress(OSError):
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{model}, {os.cpu_count()} threads"


def flatten(value, prefix=""):
    """Dotted keys to scalars; lists of scalars are joined."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from flatten(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(value, list):
        if all(not isinstance(v, (dict, list)) for v in value):
            yield prefix, ", ".join(fmt(v) for v in value)
        elif len(value) > 4:
            # A curve (e.g. seconds and PSNR per epoch): its ends; the whole is in the JSON.
            yield f"{prefix} ({len(value)} points): first", describe(value[0])
            yield f"{prefix}: last", describe(value[-1])
        else:
            for i, v in enumerate(value):
                yield from flatten(v, f"{prefix}[{i}]")
    else:
        yield prefix, fmt(value)


def describe(v):
    return ", ".join(f"{k} {fmt(x)}" if k else fmt(x) for k, x in flatten(v))


def fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def measure(binary, name, args):
    cmd = [str(binary), *args]
    if name.startswith("render") and PEER.exists() and run([sys.executable, "-c", "import torch"]).returncode == 0:
        cmd += ["--peer", str(PEER)]
    start = time.monotonic()
    proc = run(cmd)
    wall = time.monotonic() - start
    shown = "nerfgrasp " + " ".join(cmd[1:]) if args else "cargo run --release"
    entry = {"command": shown, "wall_s": round(wall, 2), "when": datetime.date.today().isoformat()}
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines()
        entry["error"] = lines[-1] if lines else f"exit {proc.returncode}"
        entry["machine"] = machine_of({})
        return entry
    if name == "main":
        summary = json.loads((ROOT / "out" / "summary.json").read_text())
        entry["result"] = {
            "seconds": summary.get("seconds"),
            "steps": {
                f"{s['index']:02} {s['command']}": f"{s['seconds']:.1f} s: {s['detail']}"
                for s in summary.get("steps", [])
            },
        }
    else:
        lines = [l for l in proc.stdout.strip().splitlines() if l.startswith("{")]
        entry["result"] = json.loads(lines[-1]) if lines else {"stdout": proc.stdout.strip()[-500:]}
    entry["machine"] = machine_of(entry["result"])
    return entry


def previous():
    if not OUT.exists():
        return {}
    text = OUT.read_text()
    start = text.find("```json\n")
    end = text.find("\n```", start + 8)
    if start < 0 or end < 0:
        return {}
    with contextlib.suppress(json.JSONDecodeError):
        return json.loads(text[start + 8:end])
    return {}


def write(results):
    lines = [
        "# Benchmarks",
        "",
        "Generated by `python3 docs/benchmarks.py`; do not edit by hand. Every figure is what the",
        "command printed, on the machine it names (CPU model, the decoder kernel's instruction set,",
        "threads) at the commit given. Compare figures only within one run on one machine: these",
        "machines' speed drifts between runs. What each workload is: [benchmarks-method.md](benchmarks-method.md).",
        "The evaluation tables (grasp success, clutter, clearing, view synthesis) take hours and are",
        "not rerun here; they are the model's reports, each made by the command written at its top:",
        "[grasps](../assets/models/shoes/grasps.md), [rescore](../assets/models/shoes/rescore.md),",
        "[pick](../assets/models/shoes/pick.md), [clear](../assets/models/shoes/clear.md),",
        "[views](../assets/models/shoes/views.md).",
        "",
        "| bench | what | command | machine | commit, date | wall s |",
        "|---|---|---|---|---|---|",
    ]
    for name, _, what in BENCHES:
        e = results.get(name)
        if not e:
            continue
        lines.append(
            f"| [{name}](#{name}) | {what} | `{e['command']}` | {e['machine']} | {e['commit']}, {e['when']} | {e['wall_s']} |"
        )
    for name, _, what in BENCHES:
        e = results.get(name)
        if not e:
            continue
        lines += ["", f"## {name}", "", f"`{e['command']}` on {e['machine']}, commit {e['commit']}, {e['when']}.", ""]
        if "error" in e:
            lines.append(f"Not measured: `{e['error']}`")
            continue
        lines += ["| figure | value |", "|---|---|"]
        for k, v in flatten(e["result"]):
            if k not in ("machine.cpu", "machine.kernel", "machine.threads", "workload"):
                lines.append(f"| `{k}` | {v} |")
    lines += ["", "## Raw results", "", "```json", json.dumps(results, indent=1, sort_keys=True), "```", ""]
    tmp = OUT.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(OUT)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", help="comma-separated bench names (default: all)")
    p.add_argument("--no-build", action="store_true", help="use the release binary as it is")
    p.add_argument("--pause", type=int, help="PID of a background job to SIGSTOP while measuring")
    a = p.parse_args()
    names = [b[0] for b in BENCHES]
    only = a.only.split(",") if a.only else names
    unknown = set(only) - set(names)
    if unknown:
        p.error(f"unknown bench {sorted(unknown)}; known: {', '.join(names)}")
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    binary = target / "release" / "nerfgrasp"
    if not a.no_build:
        subprocess.run(["cargo", "build", "--release"], cwd=ROOT, check=True)
    if not binary.exists():
        p.error(f"{binary} not found: build it with `cargo build --release`")
    results = previous()
    rev = commit()
    if a.pause:
        os.kill(a.pause, signal.SIGSTOP)
    try:
        for name, args, _ in BENCHES:
            if name not in only:
                continue
            print(f"bench {name} ...", file=sys.stderr, flush=True)
            entry = measure(binary, name, args)
            entry["commit"] = rev
            results[name] = entry
            write(results)
    finally:
        if a.pause:
            os.kill(a.pause, signal.SIGCONT)
    print(f"wrote {OUT.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
