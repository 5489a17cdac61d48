"""Byte-identity check: record what the library and the service output, and compare it with a golden set.

    .venv/bin/python bench/identical.py record OUTDIR [--only naturalness,path,service] [--processes N]
    .venv/bin/python bench/identical.py compare GOLDENDIR [--only ...] [--processes N] [--keep DIR]

It exists so that a refactor that moves code around (modules into subpackages, say) can be shown
to change no output at all: record a golden set once from the code before the refactor, then run
`compare` after every move. `compare` records into a temporary directory (or --keep DIR), then
compares file by file; it prints how many files it compared and how many are identical, and for
each differing file its name and the first difference (the first differing byte, with its line, for
BVH and text; the first differing key path, in sorted-key order, for JSON). Files missing from the
new recording and files the golden set does not have count as differences; a part whose recording
raises is reported with its traceback, the other parts are still compared, and the files it did not
write count as missing. Exit status 1 on any difference, 0 when all are identical. `--only` restricts
record and compare to some parts (a golden set recorded with every part can be compared part by part).

The code under test is the tree this script sits in (ROOT, put first on sys.path like the other
benches), so run the copy in the tree you mean to check: the script prints which `locomotion` and
`service` it imported, and warns when they are not from ROOT. OMP/OPENBLAS/MKL_NUM_THREADS are set
to 1 (always, not only when unset) before numpy is imported, so floating point is repeatable.
--processes 2 spreads the naturalness pairs over two forked processes (same bytes; 1 is the default
and takes about a minute for everything).

When modules move, only the block marked PROJECT IMPORTS below needs rewriting: it is the only
place the script names a `locomotion` or `service` module (the path bench and the naturalness
settings are copied here, not imported from the other bench scripts).

What it records (OUTDIR/<part>/...):

naturalness/ -- what bench/bench_naturalness.py runs, with its default method "natural"
    (succession natural, warp paced, method rhythm), 3 cycles:
    real/<input>__<source>.{bvh,json}: every ordered pair of the 15 Bandai-Namco walks
        (/work/shared/data/bandai/walk_*.bvh; 210 pairs): the output BVH (write_bvh) and the
        transfer report (json.dumps, sort_keys=True, indent=1);
    synthetic/<input>__<source>.{bvh,json}: every ordered pair of the bench's 7 synthetic walks
        (synth_walk(name, cycles=4, fps=30, noise=0.0); 42 pairs);
    a pair whose transfer raises TransferError gets <input>__<source>.error.txt (the message) instead.
path/ -- what bench/bench_path.py synthesizes (60 s along its 10-leg zigzag, schedule of walk_normal,
    walk_happy and walk_tired): default.{bvh,json} (the timing transfer) and plain.{bvh,json} (--plain).
service/ -- the embedded service (create_app with SQLite and files in a temporary data directory,
    no example library, 1 job worker and 1 upload worker so jobs run one after the other), driven
    over HTTP with fastapi's TestClient (the app's lifespan, its upload, job and render processes
    all run as in a real server):
    clips/<name>.json: the clip document of each upload (detected rig, key times, loop cycle) of 4
        Bandai walks (normal, tired, happy, sad), 2 Bandai-2 walks and the 2 Xia clips;
    jobs/<label>.job.json: the finished job's document (status, progress, message, error, params);
    jobs/<label>.submit.json: instead, the problem document when the submit is refused (not 202);
    jobs/<label>.bvh, jobs/<label>.report.json: the downloaded result and the job's report;
    jobs/<label>.rotations.bvh: the result in the "rotations" layout, for a few jobs.
    The jobs: cycle, transfer (defaults), transfer blend (arclength, no shift), transfer with the
    paper's succession and linear warp, a transfer on Bandai-2 walks, synthesize along a path, and
    a cycle job that fails in the worker (its error text is recorded).
_meta.json -- when, from which commit, with which Python and numpy: provenance only, never compared.

What is stripped or rewritten before JSON is written (found by recording twice and diffing; the
library's own reports -- naturalness/ and path/ -- had nothing non-deterministic and are written as
returned):
- service ids are random (session s_..., clip c_..., job j_...): every occurrence of one, in values,
  keys and inside strings (URLs such as .../jobs/j_.../result), is replaced by a stable label:
  <session>, <clip walk_normal_001>, <job transfer>;
- keys created_at, started_at, finished_at, expires_at (wall-clock timestamps) are dropped wherever
  they occur in a service document;
- for a job that did not succeed (the failing cycle job), its "progress" and "message" are dropped:
  they hold the worker's last progress write, which service.worker.Progress spaces out by wall
  time (0.1 s), so which fraction and message were written last depends on timing (its "error" is
  kept); they did not vary in the recordings here, but could on a loaded machine; a succeeded
  job's progress (1.0) and message (the quality warnings) are kept;
- the session token is never recorded; HTTP headers (etag, last-modified) are not recorded.
Nothing else varied between two recordings.
"""
from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
import warnings  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from itertools import permutations  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# ==== PROJECT IMPORTS: every `locomotion` / `service` import of this script, and nothing else here. ====
import locomotion  # noqa: E402
import locomotion_service as service  # noqa: E402
from locomotion.io.bvh import read_bvh, write_bvh  # noqa: E402
from locomotion.path.sources import plain_cycles  # noqa: E402
from locomotion.path.synthesize import synthesize  # noqa: E402
from locomotion.samples.synth import synth_walk  # noqa: E402
from locomotion.errors import TransferError  # noqa: E402
from locomotion.timing.transfer import transfer  # noqa: E402
from locomotion_service.app import create_app  # noqa: E402
from locomotion_service.config import Settings  # noqa: E402
# ==== END OF PROJECT IMPORTS ====

DATA = ROOT.parent / "shared" / "data"
PARTS = ("naturalness", "path", "service")
META = "_meta.json"   # provenance of a recording; not compared

# naturalness: as bench/bench_naturalness.py (its METHODS["natural"], SYNTHETIC, COPIES)
NATURAL = {"succession": "natural", "warp": "paced", "method": "rhythm"}
SYNTHETIC = ("basic", "female", "bouncy", "confident", "sneaky", "energetic", "tired")
COPIES = 3

# path: as bench/bench_path.py
PATH_SOURCES = ("walk_normal_001", "walk_happy_001", "walk_tired_001")
PATH_SECONDS = 60.0
PATH_SPEED = 1.62   # leg lengths a second

# service: wall-clock keys dropped from every service JSON document
STRIP_KEYS = frozenset({"created_at", "started_at", "finished_at", "expires_at"})
# ... and from the document of a job that did not succeed: its last progress write, which the worker
# spaces out by wall time (service.worker.Progress), so which fraction and message it holds varies
UNFINISHED_KEYS = frozenset({"progress", "message"})
JOB_TIMEOUT = 300.0


# --- writing --------------------------------------------------------------------------------------
def _plain(value):
    """json.dumps default: numpy scalars and arrays as Python numbers and lists."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def dumps(obj) -> str:
    return json.dumps(obj, sort_keys=True, indent=1, default=_plain) + "\n"


def write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text.encode("utf-8"))


def write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


# --- naturalness ----------------------------------------------------------------------------------
_CLIPS: dict = {}


def naturalness_clips() -> dict:
    """The bench's clips by name: the Bandai walks ("walk_happy", ...) and "synth_<profile>"."""
    clips = {p.name[:-8]: read_bvh(p) for p in sorted((DATA / "bandai").glob("walk_*.bvh"))}
    if len(clips) != 15:
        raise SystemExit(f"expected the 15 Bandai walks in {DATA / 'bandai'}, found {len(clips)}")
    for name in SYNTHETIC:
        clips[f"synth_{name}"] = synth_walk(name, cycles=4, fps=30, noise=0.0).motion
    return clips


def _one_pair(task) -> tuple[str, str, float]:
    """Transfer one pair and write its files; (group, outcome, seconds)."""
    group, a, b, folder = task
    started = time.perf_counter()
    stem = Path(folder) / group / f"{a}__{b}"
    try:
        output, report = transfer(_CLIPS[a], [(_CLIPS[b], 1.0)], cycles=COPIES, **NATURAL)
    except TransferError as error:
        write_text(stem.with_suffix(".error.txt"), str(error) + "\n")
        return group, "error", time.perf_counter() - started
    write_text(stem.with_suffix(".bvh"), write_bvh(output))
    write_text(stem.with_suffix(".json"), dumps(report))
    return group, "ok", time.perf_counter() - started


def record_naturalness(out: Path, processes: int) -> None:
    global _CLIPS
    _CLIPS = naturalness_clips()
    real = [k for k in _CLIPS if not k.startswith("synth_")]
    synth = [k for k in _CLIPS if k.startswith("synth_")]
    tasks = [("real", a, b, str(out)) for a, b in permutations(real, 2)]
    tasks += [("synthetic", a, b, str(out)) for a, b in permutations(synth, 2)]
    if processes > 1:
        import multiprocessing
        with multiprocessing.get_context("fork").Pool(processes) as pool:   # children inherit _CLIPS
            results = pool.map(_one_pair, tasks, chunksize=4)
    else:
        results = [_one_pair(task) for task in tasks]
    for group in ("real", "synthetic"):
        mine = [r for r in results if r[0] == group]
        errors = sum(1 for r in mine if r[1] == "error")
        print(f"  naturalness/{group}: {len(mine)} pairs ({errors} TransferError), "
              f"{sum(r[2] for r in mine):.1f} s of transfers")


# --- path -----------------------------------------------------------------------------------------
def zigzag(length_legs: float, segments: int = 10) -> dict:
    """bench_path.zigzag: `segments` legs, alternating 40 degrees left and right of the main direction."""
    step = length_legs / segments
    angles = np.radians(np.where(np.arange(segments) % 2 == 0, 40.0, -40.0))
    moves = np.stack([np.sin(angles), np.cos(angles)], axis=1) * step
    points = np.vstack([[0.0, 0.0], np.cumsum(moves, axis=0)])
    return {"points": points.tolist(), "units": "leg", "smooth": False}


def record_path(out: Path) -> None:
    clips = {name: read_bvh(DATA / "bandai" / f"{name}.bvh") for name in PATH_SOURCES}
    path = zigzag(PATH_SECONDS * PATH_SPEED)
    schedule = [{"timing": PATH_SOURCES[k % 3], "until": (k + 1) / 10} for k in range(10)]
    for label, plain in (("default", False), ("plain", True)):
        started = time.perf_counter()
        source = plain_cycles(clips) if plain else None
        motion, report = synthesize(clips[PATH_SOURCES[0]], path, schedule, clips, cycle_source=source)
        write_text(out / f"{label}.bvh", write_bvh(motion))
        write_text(out / f"{label}.json", dumps(report))
        print(f"  path/{label}: {motion.frame_count} frames in {time.perf_counter() - started:.1f} s")


# --- service --------------------------------------------------------------------------------------
SERVICE_CLIPS = (("bandai", "walk_normal_001"), ("bandai", "walk_tired_001"), ("bandai", "walk_happy_001"),
                 ("bandai", "walk_sad_001"), ("bandai2", "walk_masculine_001"), ("bandai2", "walk_elderly_001"),
                 ("xia", "depressed_18_000"), ("xia", "sexy_01_001"))


def service_jobs(clip: dict) -> list[tuple[str, dict, bool]]:
    """(label, request body, also download the rotations layout) of each job; `clip` maps names to ids."""
    path = {"points": [[0, 0], [8, 0], [12, 4]], "units": "leg"}
    return [
        ("cycle", {"kind": "cycle", "input": clip["walk_normal_001"], "repeat": 3}, False),
        ("transfer", {"kind": "transfer", "input": clip["walk_normal_001"], "timing": clip["walk_tired_001"],
                      "cycles": 2}, True),
        ("transfer_blend", {"kind": "transfer", "input": clip["walk_normal_001"], "method": "arclength",
                            "shift": False, "timing": [{"clip": clip["walk_tired_001"], "weight": 0.5},
                                                       {"clip": clip["walk_happy_001"], "weight": 0.5}]}, False),
        ("transfer_paper", {"kind": "transfer", "input": clip["walk_happy_001"], "timing": clip["walk_sad_001"],
                            "succession": "paper", "warp": "linear"}, False),
        ("transfer_bandai2", {"kind": "transfer", "input": clip["walk_masculine_001"],
                              "timing": clip["walk_elderly_001"], "cycles": 2}, False),
        ("synthesize", {"kind": "synthesize", "input": clip["walk_normal_001"], "path": path,
                        "schedule": [{"timing": clip["walk_normal_001"], "until": 0.5},
                                     {"timing": clip["walk_tired_001"]}]}, True),
        ("cycle_fails", {"kind": "cycle", "input": clip["walk_normal_001"], "start_stance": "LAST"}, False),
    ]


def _cleaned(value, labels: dict[str, str]):
    """A service document with the STRIP_KEYS dropped and every random id replaced by its label."""
    if isinstance(value, dict):
        return {_cleaned(k, labels): _cleaned(v, labels) for k, v in value.items() if k not in STRIP_KEYS}
    if isinstance(value, list):
        return [_cleaned(v, labels) for v in value]
    if isinstance(value, str):
        for raw, label in labels.items():
            if raw in value:
                value = value.replace(raw, label)
        return value
    return value


def record_service(out: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # starlette's deprecation note about httpx
        from fastapi.testclient import TestClient
    data_dir = Path(tempfile.mkdtemp(prefix="identical-service-")).resolve()
    settings = Settings(data_dir=data_dir, examples=False, workers=1, upload_workers=1)
    labels: dict[str, str] = {}
    started = time.perf_counter()
    try:
        with TestClient(create_app(settings)) as client:
            answer = client.post("/v1/sessions", params={"examples": "false"})
            assert answer.status_code == 201, answer.text
            sid = answer.json()["id"]
            labels[sid] = "<session>"
            client.headers["Authorization"] = f"Bearer {answer.json()['token']}"
            base = f"/v1/sessions/{sid}"
            ids = {}
            for folder, name in SERVICE_CLIPS:
                path = DATA / folder / f"{name}.bvh"
                answer = client.post(f"{base}/clips", files={"file": (path.name, path.read_bytes())})
                assert answer.status_code == 201, f"{name}: {answer.status_code} {answer.text}"
                ids[name] = answer.json()["id"]
                labels[ids[name]] = f"<clip {name}>"
                write_text(out / "clips" / f"{name}.json", dumps(_cleaned(answer.json(), labels)))
            jobs = service_jobs(ids)
            stances = len(client.get(f"{base}/clips/{ids['walk_normal_001']}").json()["analysis"]["stances"])
            submitted = []
            for label, body, rotations in jobs:
                if body.get("start_stance") == "LAST":   # the last stance: only the worker finds it cannot cycle
                    body = {**body, "start_stance": stances - 1}
                answer = client.post(f"{base}/jobs", json=body)
                if answer.status_code != 202:
                    write_text(out / "jobs" / f"{label}.submit.json",
                               dumps(_cleaned({"status_code": answer.status_code, "body": answer.json()}, labels)))
                    continue
                labels[answer.json()["id"]] = f"<job {label}>"
                submitted.append((label, answer.json()["id"], rotations))
            for label, job_id, rotations in submitted:
                deadline = time.monotonic() + JOB_TIMEOUT
                while True:
                    job = client.get(f"{base}/jobs/{job_id}").json()
                    if job["status"] in ("succeeded", "failed", "cancelled"):
                        break
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"service job {label} still {job['status']} after {JOB_TIMEOUT} s")
                    time.sleep(0.05)
                if job["status"] != "succeeded":   # the last progress write before it stopped: time-throttled
                    job = {k: v for k, v in job.items() if k not in UNFINISHED_KEYS}
                write_text(out / "jobs" / f"{label}.job.json", dumps(_cleaned(job, labels)))
                if job["status"] != "succeeded":
                    continue
                result = client.get(f"{base}/jobs/{job_id}/result")
                assert result.status_code == 200, result.text
                write_bytes(out / "jobs" / f"{label}.bvh", result.content)
                report = client.get(f"{base}/jobs/{job_id}/report")
                assert report.status_code == 200, report.text
                write_text(out / "jobs" / f"{label}.report.json", dumps(_cleaned(report.json(), labels)))
                if rotations:
                    result = client.get(f"{base}/jobs/{job_id}/result", params={"layout": "rotations"})
                    assert result.status_code == 200, result.text
                    write_bytes(out / "jobs" / f"{label}.rotations.bvh", result.content)
    finally:
        shutil.rmtree(data_dir, ignore_errors=True)
    print(f"  service: {len(SERVICE_CLIPS)} clips, {len(submitted)} jobs in {time.perf_counter() - started:.1f} s")


# --- record ---------------------------------------------------------------------------------------
def _commit() -> str:
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        return head + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def where_from() -> None:
    for module in (locomotion, service):
        origin = Path(module.__file__).resolve()
        note = "" if ROOT in origin.parents else f"   WARNING: not from {ROOT}"
        print(f"{module.__name__}: {origin}{note}")


def record(out: Path, parts: list[str], processes: int, keep_going: bool = False) -> list[str]:
    """Record `parts` into `out`; the parts that crashed (only with keep_going; else the error is raised)."""
    out.mkdir(parents=True, exist_ok=True)
    for part in parts:
        if (out / part).exists():
            shutil.rmtree(out / part)
    started = time.perf_counter()
    crashed = []
    for part in parts:
        t0 = time.perf_counter()
        try:
            if part == "naturalness":
                record_naturalness(out / part, processes)
            elif part == "path":
                record_path(out / part)
            else:
                record_service(out / part)
        except Exception:
            if not keep_going:
                raise
            crashed.append(part)
            print(f"CRASHED recording {part} (its files written so far are compared, the rest count as missing):")
            traceback.print_exc(file=sys.stdout)
        print(f"recorded {part}: {len(files_of(out, [part]))} files in {time.perf_counter() - t0:.1f} s")
    meta = {"crashed": crashed, "recorded_at": datetime.now(timezone.utc).isoformat(timespec="seconds"), "root": str(ROOT),
            "commit": _commit(), "parts": parts, "python": platform.python_version(), "numpy": np.__version__,
            "files": {part: len(files_of(out, [part])) for part in parts}}
    write_text(out / META, dumps(meta))
    print(f"recorded {sum(meta['files'].values())} files into {out} in {time.perf_counter() - started:.1f} s")
    return crashed


# --- compare --------------------------------------------------------------------------------------
def files_of(folder: Path, parts: list[str]) -> set[str]:
    found = set()
    for part in parts:
        if (folder / part).is_dir():
            found.update(p.relative_to(folder).as_posix() for p in (folder / part).rglob("*") if p.is_file())
    return found


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def first_json_difference(a, b, where: str = "$") -> str | None:
    """The path of the first differing key or item (keys in sorted order) and the two values."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in b:
                return f"{where}.{key}: only in golden"
            if key not in a:
                return f"{where}.{key}: only in new"
            found = first_json_difference(a[key], b[key], f"{where}.{key}")
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        for index, (x, y) in enumerate(zip(a, b)):
            found = first_json_difference(x, y, f"{where}[{index}]")
            if found:
                return found
        if len(a) != len(b):
            return f"{where}: {len(a)} items in golden, {len(b)} in new"
        return None
    if _same(a, b):
        return None
    return f"{where}: golden {_short(a)}, new {_short(b)}"


def _short(value, width: int = 80) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= width else text[:width] + "..."


def first_byte_difference(a: bytes, b: bytes) -> str:
    n = min(len(a), len(b))
    offset = next((i for i in range(n) if a[i] != b[i]), n)
    if offset == n:
        return f"byte {offset}: one is a prefix of the other ({len(a)} bytes in golden, {len(b)} in new)"
    line = a.count(b"\n", 0, offset) + 1
    start = a.rfind(b"\n", 0, offset) + 1
    ends = [x.find(b"\n", start) for x in (a, b)]
    golden, new = (x[start:end if end >= 0 else len(x)] for x, end in zip((a, b), ends))
    column = offset - start

    def around(text: bytes) -> str:
        return text[max(0, column - 30):column + 50].decode("utf-8", "replace")

    return f"byte {offset} (line {line}, column {column + 1}): golden {around(golden)!r}, new {around(new)!r}"


def describe(name: str, golden: bytes, new: bytes) -> str:
    if name.endswith(".json"):
        try:
            found = first_json_difference(json.loads(golden), json.loads(new))
        except ValueError:
            found = None
        if found:
            return found
    return first_byte_difference(golden, new)


def compare(golden: Path, parts: list[str], processes: int, keep: Path | None) -> int:
    if not golden.is_dir():
        raise SystemExit(f"no golden directory {golden}")
    missing_parts = [p for p in parts if not (golden / p).is_dir()]
    if missing_parts:
        print(f"the golden set has no {', '.join(missing_parts)}")
    temp = None
    if keep is None:
        temp = Path(tempfile.mkdtemp(prefix="identical-compare-"))
        new_dir = temp
    else:
        new_dir = keep
    try:
        crashed = record(new_dir, parts, processes, keep_going=True)
        old_files, new_files = files_of(golden, parts), files_of(new_dir, parts)
        differing, identical = [], 0
        for name in sorted(old_files & new_files):
            a, b = (golden / name).read_bytes(), (new_dir / name).read_bytes()
            if a == b:
                identical += 1
            else:
                differing.append((name, describe(name, a, b)))
        missing = sorted(old_files - new_files)
        extra = sorted(new_files - old_files)
        compared = len(old_files & new_files)
        print(f"\ncompared {compared} files: {identical} identical, {len(differing)} differing; "
              f"{len(missing)} missing from the new recording, {len(extra)} not in the golden set")
        for part in parts:
            mine = [n for n in old_files & new_files if n.startswith(part + "/")]
            bad = sum(1 for n, _ in differing if n.startswith(part + "/"))
            print(f"  {part}: {len(mine)} compared, {len(mine) - bad} identical")
        for name, difference in differing:
            print(f"DIFFERS {name}: {difference}")
        for name in missing:
            print(f"MISSING {name} (in the golden set, not recorded now)")
        for name in extra:
            print(f"EXTRA   {name} (recorded now, not in the golden set)")
        for part in crashed:
            print(f"CRASHED {part}: its recording raised (traceback above)")
        ok = not differing and not missing and not extra and not missing_parts and not crashed
        print("ALL IDENTICAL" if ok else "NOT IDENTICAL")
        return 0 if ok else 1
    finally:
        if temp is not None:
            shutil.rmtree(temp, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=["record", "compare"])
    parser.add_argument("directory", type=Path, help="record: where to write; compare: the golden set")
    parser.add_argument("--only", default=",".join(PARTS), help=f"comma-separated parts of {', '.join(PARTS)}")
    parser.add_argument("--processes", type=int, default=1, choices=[1, 2],
                        help="processes for the naturalness pairs (the machine has 2 cores, shared)")
    parser.add_argument("--keep", type=Path, help="compare: record into this directory and keep it")
    args = parser.parse_args()
    parts = [p.strip() for p in args.only.split(",") if p.strip()]
    unknown = [p for p in parts if p not in PARTS]
    if unknown or not parts:
        parser.error(f"--only takes parts of {', '.join(PARTS)}; got {args.only!r}")
    parts = [p for p in PARTS if p in parts]
    where_from()
    if args.command == "record":
        record(args.directory.resolve(), parts, args.processes)
    else:
        sys.exit(compare(args.directory.resolve(), parts, args.processes, args.keep and args.keep.resolve()))


if __name__ == "__main__":
    main()
