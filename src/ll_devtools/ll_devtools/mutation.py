"""scripts/mutation: mutation testing of the pure cores with cosmic-ray (docs/testing.md).

    scripts/mutation [--paths FILE ...] [--jobs 2] [--timeout S] [--out DIR] [--sample K [--seed S]]

Each core file is mutated in a copy of the repository (COPY: src, scripts, test, docs ...), never in
the working tree, and its pure-core tests run against every mutant (TESTS below: the tests that
exercise that file, no ROS). A mutant is killed when a test fails or times out; it survives when
they all pass. Operators: cosmic-ray's, less those that only repeat another on the same node
(EXCLUDED), so the score counts distinct faults; without --jit, the mutants of numba decorators
are not counted (_DECORATOR). Prints per file the score and every survivor
(line, operator, the mutated line), and as its last line `mutation score: K/N killed (P %)`.
--sample K tests K of each file's mutants drawn uniformly (seeded: the same K for the same
source), the rest marked skipped: the score is then an estimate, printed with its 95 % (Wilson)
interval, for a file whose every mutant would take hours.
Exit 0 when it ran (whatever the score), 2 on bad arguments, 1 when the unmutated tests fail.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

from .source_tree import REPO

# The pure-core tests that exercise each core file (fast, no ROS); a file not listed gets CORE_SUITE.
_BATCH = "test/test_batch.py::test_"  # the batched core's row-by-row tests of each stage
# The settings' declared bounds are a documented contract: the package READMEs' parameter tables
# (generated from the declarations, compared by test_docs) are the oracle of a mutated bound.
_DOCS = "test/test_docs.py::test_every_generated_part_is_current_and_placed"
TESTS = {
    "src/ll_fusion/ll_fusion/core/fusion.py": [
        "test/test_attitude.py",
        _BATCH + "the_batched_fusion_is_each_vehicle_alone",
        _BATCH + "a_batch_vehicle_that_cannot_see_the_sway_mode_is_unobserved_only_when_asked",
        _BATCH + "the_batched_fusion_follows_each_vehicles_changes_call_after_call",
        _BATCH + "one_vehicle_without_covariance_is_the_wrench_of_the_full_estimate",
        "test/test_fusion.py",  # NEES (5 s) last
    ],
    "src/ll_sim/ll_sim/core/dynamics.py": [  # the kernels against the numpy model first (each < 1 s)
        "test/test_kernels.py",  # the numpy model as the kernels' oracle (not in the 2026-12-24 run: 72.0 %)
        "test/test_equations.py",
        "test/test_dynamics.py",
        "test/test_hydro.py",
        _BATCH + "the_batched_dynamics_is_each_vehicle_alone",
        _DOCS,  # the bounds of DynamicsOptions
        # the sim's step through the kernels, not rk4_step's Python RK4 (equal to 1e-12, not in every bit)
        "test/test_compiled_loop.py::test_a_short_run_of_each_controller_is_the_python_loop_bit_for_bit",
    ],
    "src/ll_control/ll_control/core/controllers.py": [  # the fast first: -x stops a killed mutant early
        _DOCS,
        "test/test_supervision.py",
        _BATCH + "a_batched_law_is_each_vehicle_alone",
        "test/test_controllers.py",  # its closed-loop runs (18 of its 20 s without the JIT) last
    ],
    "src/ll_control/ll_control/core/allocation.py": [
        _DOCS,
        "test/test_allocation.py",
        _BATCH + "the_batched_allocation_is_each_vehicle_alone_with_its_warm_start",
    ],
    "src/ll_experiment/ll_experiment/compiled_loop.py": ["test/test_compiled_loop.py"],
    "src/ll_sensors/ll_sensors/core/sensor_model.py": ["test/test_vehicle_and_sensors.py"],
    "src/ll_sensors/ll_sensors/core/cloud.py": ["test/test_cloud_and_bag.py"],
    "src/ll_description/ll_description/core/elementary.py": ["test/test_elementary.py"],
    "src/ll_recording/ll_recording/core/sequence.py": ["test/test_sequence.py"],
    "src/ll_viz/ll_viz/core/scene.py": ["test/test_scene.py"],
}
DEFAULT_PATHS = list(TESTS)  # the longest first: with --jobs 2, fusion on one worker, the rest on the other
CORE_SUITE = [
    "test/test_allocation.py",
    "test/test_attitude.py",
    "test/test_batch.py",
    "test/test_controllers.py",
    "test/test_dynamics.py",
    "test/test_equations.py",
    "test/test_flow.py",
    "test/test_fusion.py",
    "test/test_hydro.py",
    "test/test_scene.py",
    "test/test_markers.py",
    "test/test_sequence.py",
    "test/test_supervision.py",
    "test/test_vehicle_and_sensors.py",
    "test/test_wire.py",
]
# Operators that only repeat another one on the same node (x * y -> x // y, x % y, x ** y ... after
# x * y -> x / y; -x -> ~x, not x after -x -> x; bitwise and shift swaps on float code).
EXCLUDED = [
    r"core/ReplaceBinaryOperator_.*_(FloorDiv|Mod|Pow|LShift|RShift|BitOr|BitXor|BitAnd|MatMult)$",
    r"core/ReplaceBinaryOperator_(FloorDiv|Mod|LShift|RShift|BitOr|BitXor|BitAnd|MatMult)_.*",
    r"core/ReplaceUnaryOperator_.*_(Invert|Not|UAdd)$",
    r"core/ReplaceUnaryOperator_(Invert|Not|UAdd)_.*",
]
COPY = ("src", "scripts", "test", "docs", "README.md", "pyproject.toml", "pytest.ini")
# A numba decorator's mutants (removed, cache=False, _nrt=True) are not counted without --jit: the
# tests then run the kernels as the Python they are written in, where no decorator applies, so no
# test can see them (test_kernels covers the compiled kernels and their cache, with the JIT).
_DECORATOR = re.compile(r"^\s*(@numba\.|\w+ = numba\.njit\()")


def _copy_repo(dst: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache", "mutants")
    for name in COPY:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=ignore, symlinks=True)
        else:
            shutil.copy2(src, dst / name)


def _test_command(tests: list[str], timeout: float) -> str:
    return f"{sys.executable} -m pytest -x -q -p no:cacheprovider --timeout={int(timeout)} " + " ".join(tests)


def _config(path: str, tests: list[str], timeout: float) -> str:
    cmd = _test_command(tests, timeout)
    excluded = ", ".join(f"'{e}'" for e in EXCLUDED)
    return (
        "[cosmic-ray]\n"
        f'module-path = "{path}"\n'
        f"timeout = {timeout}\n"
        "excluded-modules = []\n"
        f'test-command = "{cmd}"\n\n'
        "[cosmic-ray.distributor]\n"
        'name = "local"\n\n'
        "[cosmic-ray.filters.operators-filter]\n"
        f"exclude-operators = [{excluded}]\n"
    )


def _bin(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def _digest(path: str) -> str:
    import hashlib

    return hashlib.sha256((REPO / path).read_bytes()).hexdigest()


def _decorator_lines(path: str) -> set[int]:
    """The (1-based) numbers of the core file's numba decorator lines (see _DECORATOR)."""
    lines = (REPO / path).read_text().splitlines()
    return {i for i, text in enumerate(lines, 1) if _DECORATOR.match(text)}


def _on_decorator(decorators: set[int], item) -> bool:
    return item.mutations[0].start_pos[0] in decorators


def _skip(db: Path, skipped: Callable, why: str) -> None:
    """Mark the pending mutants for which skipped(item) holds skipped, saying why."""
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(db)) as w:
        for item in list(w.pending_work_items):
            if skipped(item):
                w.set_result(item.job_id, WorkResult(WorkerOutcome.SKIPPED, output=why))


def _skip_decorators(db: Path, path: str) -> None:
    """Mark the mutants on numba decorator lines skipped (see _DECORATOR)."""
    decorators = _decorator_lines(path)
    _skip(db, lambda item: _on_decorator(decorators, item), "numba decorator, without --jit")


def sampled(job_ids: list[str], k: int, seed: int) -> set[str]:
    """k of job_ids drawn uniformly without replacement, the same for the same ids and seed (the
    ids sorted first: cosmic-ray's order of its work items is not part of the draw)."""
    import random

    ids = sorted(job_ids)
    return set(random.Random(seed).sample(ids, min(k, len(ids))))


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a proportion k of n (95 % for z = 1.96): a sample's score is
    an estimate of the file's; (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * ((p * (1.0 - p) / n + z * z / (4 * n * n)) ** 0.5) / d
    return max(0.0, c - h), min(1.0, c + h)


def mutant_key(item) -> str:
    """What a work item mutates (module, operator, occurrence, span), the same at every `cosmic-ray
    init` of the same source; its job id is not (a fresh uuid4 at each init)."""
    return ";".join(
        f"{m.module_path.as_posix()}:{m.operator_name}:{m.occurrence}:{m.start_pos}:{m.end_pos}" for m in item.mutations
    )


def sample_items(items: list, k: int, seed: int) -> set[str]:
    """The job ids of k of the work items, drawn by sampled() over their mutant_keys: the same
    mutants for the same source and seed, whatever their job ids."""
    by_key = {mutant_key(i): i.job_id for i in items}
    if len(by_key) != len(items):
        raise RuntimeError("two work items mutate the same span with the same operator and occurrence")
    return {by_key[key] for key in sampled(list(by_key), k, seed)}


def _keep_sample(db: Path, k: int, seed: int) -> None:
    """Mark every pending mutant outside a sample of k skipped (--sample)."""
    from cosmic_ray.work_db import use_db

    with use_db(str(db)) as w:
        keep = sample_items(list(w.pending_work_items), k, seed)
    _skip(db, lambda item: item.job_id not in keep, f"not in the sample of {k}")


def run_file(
    path: str,
    timeout: float,
    out: Path,
    log,
    resume: bool = False,
    recheck: bool = False,
    jit: bool = False,
    sample: int = 0,
    seed: int = 0,
) -> dict:
    """Mutate one core file in a copy of the repo; returns its results. resume: test the mutants
    not yet tested; recheck: test the survivors again with today's tests (both only while the core
    file is the one the session was made from, in the same mode). jit False: the tests run with
    NUMBA_DISABLE_JIT=1, so the compiled kernels run as the Python they are written in (a mutant
    of a kernel source would otherwise recompile every kernel, 10-30 s a mutant). sample > 0: only
    that many of the mutants, drawn with seed, are tested (the rest skipped)."""
    from cosmic_ray.mutating import mutate_and_test
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    tests = TESTS.get(path, CORE_SUITE)
    name = Path(path).stem
    with tempfile.TemporaryDirectory(prefix=f"ll_mutation_{name}_") as tmp:
        root = Path(tmp)
        _copy_repo(root)
        cfg, db = root / "cosmic-ray.toml", out / f"{name}.sqlite"
        stamp = out / f"{name}.sha256"
        digest = _digest(path) + (":jit" if jit else ":python") + (f":sample{sample}:{seed}" if sample else "")
        cfg.write_text(_config(path, tests, timeout))
        if (resume or recheck) and db.exists() and (not stamp.exists() or stamp.read_text() != digest):
            raise RuntimeError(
                f"{path} changed (or --jit) since its session in {db} was made: run without --resume/--recheck"
            )
        if not (resume or recheck):
            db.unlink(missing_ok=True)
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", NUMBA_DISABLE_JIT="0" if jit else "1", LL_REPO=str(root))
        on_decorator = _decorator_lines(path)
        base = subprocess.run(
            cfg_cmd := [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
        )
        if base.returncode != 0:
            raise RuntimeError(f"{path}: the unmutated tests fail ({' '.join(cfg_cmd)}):\n{base.stdout[-2000:]}")
        if not db.exists():  # else: --resume, the mutants not yet tested
            for cmd in (
                [_bin("cosmic-ray"), "init", str(cfg), str(db)],
                [_bin("cr-filter-operators"), str(db), str(cfg)],
            ):
                subprocess.run(cmd, cwd=root, env=env, check=True, capture_output=True)
            stamp.write_text(digest)
            if not jit:
                _skip_decorators(db, path)
            if sample:
                _keep_sample(db, sample, seed)
        if recheck:
            with use_db(str(db)) as w:
                again = [
                    i
                    for i, r in w.completed_work_items
                    if r.test_outcome == TestOutcome.SURVIVED and (jit or not _on_decorator(on_decorator, i))
                ]
            log(f"{path}: {len(again)} survivors tested again")
            cmd = _test_command(tests, timeout)
            here, before = os.getcwd(), {k: os.environ.get(k) for k in ("NUMBA_DISABLE_JIT", "LL_REPO")}
            os.chdir(root)  # cosmic-ray mutates module_path relative to the working directory
            os.environ.update({k: env[k] for k in before})  # its test command's environment
            try:
                for item in again:
                    result = mutate_and_test(item.mutations, cmd, timeout)
                    with use_db(str(db)) as w:
                        w.set_result(item.job_id, result)
            finally:
                os.chdir(here)
                for k, v in before.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
        with use_db(str(db)) as w:
            total = sum(1 for _ in w.pending_work_items)
        log(f"{path}: {total} mutants, tests {' '.join(tests)}")
        proc = subprocess.Popen(
            [_bin("cosmic-ray"), "exec", str(cfg), str(db)],
            cwd=root,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        last = time.monotonic()
        while proc.poll() is None:
            time.sleep(2.0)
            if time.monotonic() - last > 30:
                last = time.monotonic()
                with use_db(str(db)) as w:
                    done = sum(1 for _ in w.completed_work_items) - (w.num_work_items - total)
                log(f"{path}: {max(done, 0)}/{total}")
        if proc.returncode != 0:
            raise RuntimeError(f"{path}: cosmic-ray exec failed: {proc.stderr.read()[-2000:]}")
        killed, survived, incompetent, decorators = 0, [], 0, 0
        with use_db(str(db)) as w:
            for item, result in w.completed_work_items:
                if not jit and _on_decorator(on_decorator, item):
                    decorators += 1
                    continue
                if result.worker_outcome == WorkerOutcome.SKIPPED:
                    continue
                if result.test_outcome == TestOutcome.SURVIVED:
                    m = item.mutations[0]
                    line = m.start_pos[0]
                    src_line = (REPO / path).read_text().splitlines()[line - 1].strip()
                    new = [
                        d[1:].strip()
                        for d in (result.diff or "").splitlines()
                        if d.startswith("+") and not d.startswith("+++")
                    ]
                    survived.append(
                        (line, m.operator_name.split("/")[-1], m.occurrence, src_line, new[0] if new else "")
                    )
                elif result.test_outcome == TestOutcome.INCOMPETENT:
                    incompetent += 1
                else:
                    killed += 1
    return {
        "path": path,
        "sample": sample,
        "killed": killed,
        "survived": sorted(survived),
        "incompetent": incompetent,
        "decorators": decorators,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="scripts/mutation", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--paths", nargs="+", default=DEFAULT_PATHS, metavar="FILE", help="core files (repo-relative)")
    ap.add_argument("--jobs", type=int, default=2, help="files mutated at once, each in its own copy")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per mutant's test run (then: killed)")
    ap.add_argument("--out", type=Path, default=REPO / "mutation", help="where the session databases go")
    ap.add_argument("--resume", action="store_true", help="go on with the sessions in --out (same source)")
    ap.add_argument("--recheck", action="store_true", help="test the sessions' survivors again (same source)")
    ap.add_argument(
        "--jit",
        action="store_true",
        help="run the tests with the kernels compiled (default: NUMBA_DISABLE_JIT=1, the kernels as Python)",
    )
    ap.add_argument(
        "--sample", type=int, default=0, metavar="K", help="test K of each file's mutants, drawn uniformly (0: all)"
    )
    ap.add_argument("--seed", type=int, default=0, help="the seed of --sample's draw")
    args = ap.parse_args(argv)
    if args.sample < 0:
        ap.error("--sample must be >= 0")
    paths = []
    for p in args.paths:
        rel = os.path.relpath(Path(p).resolve(), REPO) if Path(p).is_absolute() or Path(p).exists() else p
        if not (REPO / rel).is_file() or not rel.endswith(".py") or rel.startswith(".."):
            ap.error(f"--paths: {p} is not a Python file of this repository")
        paths.append(rel)
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    lock = threading.Lock()

    def log(text: str) -> None:
        with lock:
            print(text, flush=True)

    results = []
    try:
        with ThreadPoolExecutor(1 if args.recheck else args.jobs) as pool:  # recheck changes directory: one at a time
            for r in pool.map(
                lambda p: run_file(
                    p, args.timeout, args.out, log, args.resume, args.recheck, args.jit, args.sample, args.seed
                ),
                paths,
            ):
                results.append(r)
    except RuntimeError as exc:
        print(f"mutation: {exc}", file=sys.stderr)
        return 1
    K = N = 0
    for r in results:
        n = r["killed"] + len(r["survived"])
        K, N = K + r["killed"], N + n
        lo, hi = wilson(r["killed"], n)
        print(
            f"{r['path']}: {r['killed']}/{n} killed ({100 * r['killed'] / max(n, 1):.1f} %)"
            + (
                f" of a sample of {r['sample']} (seed {args.seed}; 95 % interval {100 * lo:.1f}-{100 * hi:.1f} %)"
                if r["sample"]
                else ""
            )
            + (f", {r['incompetent']} incompetent (not counted)" if r["incompetent"] else "")
            + (f", {r['decorators']} on numba decorators (not counted without --jit)" if r["decorators"] else "")
        )
        for line, op, occ, old, new in r["survived"]:
            print(f"  survived: line {line}, {op} #{occ}: {old}  ->  {new}")
    print(f"mutation score: {K}/{N} killed ({100 * K / max(N, 1):.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
