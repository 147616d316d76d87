#!/usr/bin/env python3
"""Peers side by side with hdma, in one run (started by benches/peers.sh).

For every input volume (.vol, Version 2 raw or Version 3 zlib):

* `hdma bench --json` (gpu and cpu backends: whole extended build and each stage);
* `edt.edtsq(binary, black_border=True, parallel=1)`: the squared EDT of the `edt` package,
  single thread, outside the grid = background (hdma's default border mode `background`);
* `scipy.ndimage.distance_transform_edt` on the grid padded with one background voxel (so
  that outside the grid is background too), squared for the comparison; run in a process
  whose environment has OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE removed;
* exactness: both peers' DT² against `hdma edt` (gpu and cpu) byte for byte;
* the memory-bandwidth floor of the EDT (`hdma bench --bandwidth`, and numpy's copy as a
  cross-check): three passes that each read and write 4 bytes per voxel.

Prints Markdown tables (our stages, peers, ratios, targets) and writes everything as JSON
(`--out`, default target/peers/results.json). Medians over `--runs` runs after one warm-up;
inputs of at least `--large-voxels` voxels use `--large-runs`.
"""
import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import zlib


# ---- volumes -------------------------------------------------------------------------------


def read_vol_header(path):
    """The header fields of a .vol file and the offset of its data."""
    fields = {}
    with open(path, "rb") as f:
        head = f.read(64 * 1024)
    pos = 0
    while True:
        nl = head.index(b"\n", pos)
        line = head[pos:nl].rstrip(b"\r")
        pos = nl + 1
        if line == b".":
            return fields, pos
        key, _, value = line.decode("ascii").partition(":")
        fields[key.strip()] = value.strip()


def vol_dims(path):
    fields, _ = read_vol_header(path)
    return int(fields["X"]), int(fields["Y"]), int(fields["Z"])


def load_binary(path, threshold=0):
    """The object `value > threshold` as uint8 0/1, shape (Z, Y, X) (x fastest, as hdma)."""
    import numpy as np

    fields, off = read_vol_header(path)
    x, y, z = int(fields["X"]), int(fields["Y"]), int(fields["Z"])
    with open(path, "rb") as f:
        f.seek(off)
        data = f.read()
    version = int(fields.get("Version", "2"))
    if version == 3:
        data = zlib.decompress(data)
    elif version != 2:
        raise SystemExit(f"{path}: unsupported .vol Version {version}")
    if len(data) != x * y * z:
        raise SystemExit(f"{path}: expected {x * y * z} voxel bytes, found {len(data)}")
    a = np.frombuffer(data, dtype=np.uint8).reshape(z, y, x)
    return (a > threshold).astype(np.uint8)


# ---- worker: one peer on one input ----------------------------------------------------------


def worker(args):
    import numpy as np

    binary = load_binary(args.input, args.threshold)
    if args.worker == "edt":
        import edt

        def run():
            return edt.edtsq(binary, black_border=True, parallel=1)

        version = getattr(edt, "__version__", None)
        if version is None:
            try:
                from importlib.metadata import version as v

                version = v("edt")
            except Exception:  # noqa: BLE001
                version = "?"
    else:
        import scipy
        from scipy import ndimage

        def run():
            padded = np.pad(binary, 1)
            return ndimage.distance_transform_edt(padded)

        version = scipy.__version__
    times = []
    out = None
    for i in range(args.peer_warmup + args.runs):
        out = None
        t = time.perf_counter()
        out = run()
        dt = time.perf_counter() - t
        if i >= args.peer_warmup:
            times.append(dt)
    if args.worker == "scipy":
        dt2 = np.rint(out[1:-1, 1:-1, 1:-1] ** 2)
    else:
        dt2 = out
    equal = {}
    for name, path in (("gpu", args.hdma_gpu), ("cpu", args.hdma_cpu)):
        if path and os.path.exists(path):
            ours = np.fromfile(path, dtype="<u4").reshape(binary.shape)
            equal[name] = bool(np.array_equal(ours.astype(np.float64), dt2.astype(np.float64)))
        else:
            equal[name] = None
    print(
        json.dumps(
            {
                "tool": args.worker,
                "version": version,
                "dtype": str(out.dtype),
                "times_s": times,
                "median_s": statistics.median(times),
                "min_s": min(times),
                "max_s": max(times),
                "equal_to_hdma": equal,
                "max_dt2": float(dt2.max()),
                "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                "env_openblas": {
                    k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")
                },
            }
        )
    )


def numpy_bandwidth(mib=256, reps=5):
    import numpy as np

    src = np.arange(mib * (1 << 20) // 4, dtype=np.uint32)
    dst = np.ones_like(src)
    best = 0.0
    for _ in range(reps):
        t = time.perf_counter()
        np.copyto(dst, src)
        best = max(best, 2 * src.nbytes / (time.perf_counter() - t) / 1e9)
    return best


# ---- driver ---------------------------------------------------------------------------------


def log(msg):
    print(f"peers: {msg}", file=sys.stderr, flush=True)


def run_json(cmd, env=None):
    log(" ".join(cmd))
    p = subprocess.run(cmd, stdout=subprocess.PIPE, env=env, check=False)
    if p.returncode != 0:
        log(f"FAILED ({p.returncode}): {' '.join(cmd)}")
        return None
    try:
        return json.loads(p.stdout)
    except json.JSONDecodeError as e:
        log(f"unreadable output of {' '.join(cmd)}: {e}")
        return None


def stage(run, key):
    for s in run.get("stages", []):
        if s["key"] == key:
            return s["stat"]
    return None


def fmt(s):
    if s is None:
        return "–"
    if s >= 100:
        return f"{s:.1f} s"
    if s >= 1:
        return f"{s:.2f} s"
    if s >= 0.1:
        return f"{s * 1e3:.0f} ms"
    if s >= 0.001:
        return f"{s * 1e3:.1f} ms"
    return f"{s * 1e6:.0f} µs"


def cell(stat):
    if stat is None:
        return "–"
    if stat.get("n", 1) > 1:
        return f"{fmt(stat['median_s'])} ({fmt(stat['min_s'])}–{fmt(stat['max_s'])})"
    return fmt(stat["median_s"])


def ratio(a, b):
    if a is None or b is None or b == 0:
        return "–"
    return f"{a / b:.2f}×"


def med(stat):
    return None if stat is None else stat["median_s"]


def by_backend(ir, name):
    for r in ir["results"]:
        if r["backend"] == name:
            return r
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", nargs="*")
    ap.add_argument("--hdma", default="target/release/hdma")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--large-runs", type=int, default=1)
    ap.add_argument("--large-voxels", type=int, default=1 << 27)
    ap.add_argument("--large-warmup", type=int, default=1,
                    help="warm-up builds (hdma) and calls (peers) of large inputs")
    ap.add_argument("--large-stage-runs", type=int, default=None,
                    help="rounds of large inputs that also time each stage (default: all)")
    ap.add_argument("--threshold", type=int, default=0)
    ap.add_argument("--out", default="target/peers/results.json")
    ap.add_argument("--skip-hdma-bench", action="store_true", help="peers only")
    ap.add_argument("--worker", choices=["edt", "scipy"], help=argparse.SUPPRESS)
    ap.add_argument("--input", help=argparse.SUPPRESS)
    ap.add_argument("--hdma-gpu", help=argparse.SUPPRESS)
    ap.add_argument("--hdma-cpu", help=argparse.SUPPRESS)
    ap.add_argument("--peer-warmup", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args)
    if not args.inputs:
        ap.error("give input volumes")

    started = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="hdma-peers-", dir=os.path.dirname(os.path.abspath(args.out)))
    results = {"date_utc": started, "inputs": [], "uptime_start": open("/proc/loadavg").read().strip()}

    bw = run_json([args.hdma, "bench", "--bandwidth", "--json"])
    results["bandwidth"] = bw["bandwidth"] if bw else None
    results["machine"] = bw["machine"] if bw else None
    # The same test over 1 GiB buffers, far beyond any cache, for comparison.
    bw1g = run_json([args.hdma, "bench", "--bandwidth", "--bandwidth-mib", "1024", "--json"])
    results["bandwidth_1gib"] = bw1g["bandwidth"] if bw1g else None
    results["numpy_copy_gbs"] = numpy_bandwidth()
    log(f"numpy copy: {results['numpy_copy_gbs']:.2f} GB/s")
    if results["bandwidth"]:
        # The floor is a lower bound: use the highest bandwidth any of the tests reached.
        results["floor_gbs"] = max(results["bandwidth"]["best_gbs"], results["numpy_copy_gbs"])

    for path in args.inputs:
        name = os.path.basename(path)
        x, y, z = vol_dims(path)
        voxels = x * y * z
        large = voxels >= args.large_voxels
        runs = args.large_runs if large else args.runs
        extra = []
        if large:
            extra += ["--warmup", str(args.large_warmup)]
            if args.large_stage_runs is not None:
                extra += ["--stage-runs", str(args.large_stage_runs)]
        entry = {"name": name, "path": path, "dims": [x, y, z], "voxels": voxels, "runs": runs,
                 "hdma_bench_extra_args": extra}
        log(f"=== {name} {x}x{y}x{z}, {runs} run(s)")
        if not args.skip_hdma_bench:
            rep = run_json([args.hdma, "bench", "--json", "--runs", str(runs), "--threshold", str(args.threshold)] + extra + [path])
            entry["hdma"] = rep["inputs"][0] if rep else None
            if rep:
                results["config"] = rep["config"]
        outs = {}
        for backend in ("gpu", "cpu"):
            out = os.path.join(tmp, f"{name}.{backend}.dt2")
            cmd = [args.hdma, "edt", path, "--backend", backend, "--out", out, "--force", "--threshold", str(args.threshold)]
            log(" ".join(cmd))
            t = time.perf_counter()
            ok = subprocess.run(cmd, check=False).returncode == 0
            entry[f"hdma_edt_cli_{backend}_s"] = time.perf_counter() - t
            outs[backend] = out if ok else None
        for tool in ("edt", "scipy"):
            env = dict(os.environ)
            if tool == "scipy":
                # On some machines these are set; unset them for the scipy command only.
                env.pop("OPENBLAS_CORETYPE", None)
                env.pop("OPENBLAS_L2_SIZE", None)
            cmd = [sys.executable, os.path.abspath(__file__), "--worker", tool, "--input", path,
                   "--runs", str(runs), "--threshold", str(args.threshold),
                   "--peer-warmup", str(args.large_warmup if large else 1)]
            if outs["gpu"]:
                cmd += ["--hdma-gpu", outs["gpu"]]
            if outs["cpu"]:
                cmd += ["--hdma-cpu", outs["cpu"]]
            entry[tool] = run_json(cmd, env=env)
        for o in outs.values():
            if o and os.path.exists(o):
                os.remove(o)
        results["inputs"].append(entry)
    results["date_utc_end"] = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())
    results["uptime_end"] = open("/proc/loadavg").read().strip()
    try:
        os.rmdir(tmp)
    except OSError:
        pass
    with open(args.out, "w") as f:
        json.dump(results, f, indent=1)
    print(render(results))
    log(f"wrote {args.out}")


# ---- tables ---------------------------------------------------------------------------------


def render(res):
    o = []
    w = o.append
    m = res.get("machine") or {}
    w(f"Run {res['date_utc']} – {res.get('date_utc_end')} UTC; load average at start {res.get('uptime_start')}, at end {res.get('uptime_end')}.")
    if m:
        w(f"Machine: {m['nproc']} cores, {m['cpu_model']}, {m['mem_total_bytes'] / 2**30:.1f} GiB.")
    devs = []
    for e in res["inputs"]:
        for r in (e.get("hdma") or {}).get("results", []):
            d = f"{r['backend']}: {r['device']}"
            if d not in devs:
                devs.append(d)
    for d in devs:
        w(f"Device {d}.")
    bw = res.get("bandwidth")
    if bw:
        w(
            f"Memory bandwidth (2 × {bw['buffer_mib']} MiB, read + write counted, best of 5): copy "
            f"{bw['copy_all_gbs']:.2f} GB/s on {bw['threads']} threads ({bw['copy_1t_gbs']:.2f} single thread), "
            f"stream {bw['stream_all_gbs']:.2f} GB/s ({bw['stream_1t_gbs']:.2f} single thread); numpy copy "
            f"{res.get('numpy_copy_gbs', 0):.2f} GB/s (single thread). EDT floor = 24 B/voxel at the best of these, {res['floor_gbs']:.2f} GB/s "
            f"(single-thread floor at {max(bw['best_1t_gbs'], res.get('numpy_copy_gbs', 0)):.2f} GB/s)."
        )
    b1 = res.get("bandwidth_1gib")
    if b1:
        w(
            f"Same test over 2 × 1 GiB: copy {b1['copy_all_gbs']:.2f} GB/s ({b1['copy_1t_gbs']:.2f} single thread), "
            f"stream {b1['stream_all_gbs']:.2f} GB/s ({b1['stream_1t_gbs']:.2f} single thread)."
        )
    w("")

    # Our stages: one table per backend, one column per input.
    keys = [
        ("edt_finest", "EDT, finest level"),
        ("edt_call", "EDT call incl. DT² read-back, finest level"),
        ("edt", "EDT, all levels"),
        ("power", "power labeling incl. fused RDMA marking, all levels"),
        ("rdma", "separate RDMA kernels (overflow compaction only)"),
        ("medial_axis", "medial axis (EDT + power/RDMA + ball list to host), all levels"),
        ("or_reduce", "OR reduction, all levels"),
        ("linking", "linking"),
        ("reconstruction", "reconstruction (union of grown balls), all levels"),
        ("extension", "extension (radius growth + reconstruction)"),
        ("error", "error (Hamming at the finest grid), all levels"),
        ("read_back", "read-back of the finest field (gpu: 4 B/voxel)"),
        ("upload", "upload of the finest grid (host side)"),
    ]
    rows = [
        ("device creation (once per process)", lambda e, r: fmt(r.get("device_creation_s"))),
        ("pipeline compilation (once per process)", lambda e, r: fmt(r.get("pipeline_compilation_s"))),
        ("first build (warm-up)", lambda e, r: fmt(r["warmup_s"][0] if r.get("warmup_s") else None)),
        ("**whole extended build**", lambda e, r: "**" + cell(r["build"]) + "**"),
        ("voxels per second (grid voxels / median build)", lambda e, r: f"{r['voxels_per_s'] / 1e6:.2f} M/s"),
        ("instrumented build (gpu: profiled, stages serialised)", lambda e, r: cell(r.get("instrumented_build"))),
    ]
    for k, label in keys:
        rows.append((label, (lambda k: lambda e, r: cell(stage(r, k)))(k)))
    rows.append(("peak host memory, one build", lambda e, r: f"{(r['memory']['build_peak_bytes'] or r['memory']['process_peak_bytes']) / 2**20:.0f} MiB = {r['memory']['peak_bytes_per_voxel']:.1f} B/voxel"))
    rows.append(("… of which added by the build (peak − resident before)", lambda e, r: "–" if r["memory"].get("added_bytes_per_voxel") is None else f"{r['memory']['added_bytes_per_voxel']:.1f} B/voxel"))
    rows.append(("bytes read back from the device per build", lambda e, r: "–" if r.get("read_back_bytes_per_build") is None else f"{r['read_back_bytes_per_build'] / 2**20:.2f} MiB"))
    for b in ("gpu", "cpu"):
        cols = []
        for e in res["inputs"]:
            r = by_backend(e["hdma"], b) if e.get("hdma") else None
            if r:
                cols.append((e, r))
        if not cols:
            continue
        w(f"### hdma, {b} backend (median (min–max) over the runs)")
        w("")
        hdr = ["stage"] + [f"{e['name']} ({e['runs']} run{'s' if e['runs'] > 1 else ''})" for e, _ in cols]
        w("| " + " | ".join(hdr) + " |")
        w("|" + "---|" * len(hdr))
        for label, f in rows:
            w("| " + " | ".join([label] + [f(e, r) for e, r in cols]) + " |")
        w("")
        # Kernels (gpu, profiled) or CPU twins, summed over the levels.
        names = []
        for _, r in cols:
            for k in r.get("kernels", []):
                if k["key"] not in names:
                    names.append(k["key"])
        if names:
            w(f"{'GPU kernels (profiled: each submitted and waited for alone)' if b == 'gpu' else 'CPU twins'}, summed over the levels of one build:")
            w("")
            w("| " + " | ".join(["kernel"] + [e["name"] for e, _ in cols]) + " |")
            w("|" + "---|" * (len(cols) + 1))
            for n in names:
                cells = []
                for _, r in cols:
                    st = next((k["stat"] for k in r.get("kernels", []) if k["key"] == n), None)
                    cells.append(cell(st))
                w("| " + " | ".join([n] + cells) + " |")
            w("")
    agree = [f"{e['name']}: {'yes' if (e.get('hdma') or {}).get('backends_agree') else 'NO'}" for e in res["inputs"] if e.get("hdma")]
    w("GPU and CPU trees identical (sphere counts and errors per level): " + ", ".join(agree) + ".")
    w("")

    # Peers.
    w("### EDT: peers and hdma (median (min–max))")
    w("")
    w("| input | edt.edtsq (1 thread) | scipy distance_transform_edt | hdma gpu EDT kernels | hdma gpu EDT call (+read-back) | hdma cpu EDT | floor (all threads) | floor (1 thread) | DT² equal to hdma (edt / scipy) |")
    w("|---|---|---|---|---|---|---|---|---|")
    for e in res["inputs"]:
        h = e.get("hdma") or {}
        g, c = by_backend(h, "gpu") if h else None, by_backend(h, "cpu") if h else None
        ed, sc = e.get("edt"), e.get("scipy")
        floor = floor1 = None
        if bw:
            floor = 24 * e["voxels"] / (res["floor_gbs"] * 1e9)
            floor1 = 24 * e["voxels"] / (max(bw["best_1t_gbs"], res.get("numpy_copy_gbs", 0)) * 1e9)
        def eq(p):
            if not p:
                return "–"
            v = p["equal_to_hdma"]
            return "/".join({True: "yes", False: "NO", None: "–"}[v[k]] for k in ("gpu", "cpu"))
        w(
            f"| {e['name']} | {cell(ed)} | {cell(sc)} | {cell(stage(g, 'edt_finest')) if g else '–'} | "
            f"{cell(stage(g, 'edt_call')) if g else '–'} | {cell(stage(c, 'edt_call')) if c else '–'} | "
            f"{fmt(floor)} | {fmt(floor1)} | edt {eq(ed)}, scipy {eq(sc)} (gpu/cpu) |"
        )
    w("")

    # Ratios.
    w("### Ratios")
    w("")
    w("| input | gpu EDT kernels / edt.edtsq | gpu EDT call / edt.edtsq | cpu EDT / edt.edtsq | scipy / edt.edtsq | gpu EDT kernels / floor | gpu whole build / edt.edtsq | gpu whole build / cpu whole build |")
    w("|---|---|---|---|---|---|---|---|")
    for e in res["inputs"]:
        h = e.get("hdma") or {}
        g, c = (by_backend(h, "gpu"), by_backend(h, "cpu")) if h else (None, None)
        ed = med(e.get("edt"))
        floor = 24 * e["voxels"] / (res["floor_gbs"] * 1e9) if bw else None
        gk = med(stage(g, "edt_finest")) if g else None
        gc = med(stage(g, "edt_call")) if g else None
        cc = med(stage(c, "edt_call")) if c else None
        gb = g["build"]["median_s"] if g else None
        cb = c["build"]["median_s"] if c else None
        w(f"| {e['name']} | {ratio(gk, ed)} | {ratio(gc, ed)} | {ratio(cc, ed)} | {ratio(med(e.get('scipy')), ed)} | {ratio(gk, floor)} | {ratio(gb, ed)} | {ratio(gb, cb)} |")
    w("")

    # Targets.
    w("### Targets")
    w("")
    by_dims = {}
    for e in res["inputs"]:
        by_dims.setdefault(tuple(e["dims"]), e)
    e256 = by_dims.get((256, 256, 256))
    e512 = by_dims.get((512, 512, 512))

    def get(e, b):
        h = (e or {}).get("hdma")
        return by_backend(h, b) if h else None

    def verdict(ok):
        return "**met**" if ok else "**not met**"

    if e256:
        g = get(e256, "gpu")
        ed = med(e256.get("edt"))
        if g and ed:
            k, c = med(stage(g, "edt_finest")), med(stage(g, "edt_call"))
            w(f"- EDT at 256³ ({e256['name']}) not slower than edt.edtsq single thread ({fmt(ed)}): "
              f"kernels {fmt(k)} → {verdict(k <= ed)}; with the DT² read-back to the host (like-for-like with edtsq, which returns a host array) {fmt(c)} → {verdict(c <= ed)}.")
        if g:
            b = g["build"]["median_s"]
            w(f"- Whole extended build of {e256['name']} ≲ 1.1 s on the gpu backend: {fmt(b)} → {verdict(b <= 1.1)}"
              + (f" (cpu backend: {fmt(get(e256, 'cpu')['build']['median_s'])})" if get(e256, "cpu") else "") + ".")
    if e256 and e512:
        for b in ("gpu", "cpu"):
            a, z = get(e256, b), get(e512, b)
            if a and z:
                r = z["build"]["median_s"] / a["build"]["median_s"]
                w(f"- time(512³)/time(256³) ≤ 9, {b} whole build: {fmt(z['build']['median_s'])} / {fmt(a['build']['median_s'])} = {r:.2f} → {verdict(r <= 9)}.")
    for e in (e256, e512):
        if not e:
            continue
        for b in ("gpu", "cpu"):
            r = get(e, b)
            if r:
                p = r["memory"]["peak_bytes_per_voxel"]
                w(f"- Peak host memory ≤ 24 B per finest voxel, {e['name']} {b}: {p:.1f} B/voxel ({(r['memory']['build_peak_bytes'] or r['memory']['process_peak_bytes']) / 2**20:.0f} MiB) → {verdict(p <= 24)}.")
    return "\n".join(o)


if __name__ == "__main__":
    sys.exit(main())
