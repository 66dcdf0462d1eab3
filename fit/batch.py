"""`hairfit batch`: a folder of cuts fitted in worker processes or on Ray, resumably, into one report.

Every sub-folder of the cuts folder is a cut: its frames (PNG, JPEG, WebP) in name order,
fitted as one sequence by `fit_cut`, the one per-cut job (`run_batch(job=...)` takes
another). A cut is a whole hairstyle (`fit.solving.hairstyle.fit_hairstyle`: every lock a
bundle, on a head) unless its `cut.json` names one lock (`CUT_SPEC`). Each cut writes into
`OUT/<cut>/`: `keyframes.json` after every frame, `frames.json` (the frames' reports),
`sheet.png` (each drawn frame beside its fit) and `status.json` (running, ok or failed,
with the row), all atomically; a finished cut is skipped by the next run, a cut cut short
resumes at its last finished frame. The parent process holds only the rows;
`OUT/report.json` and `OUT/index.html` are rewritten as cuts finish.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from fit.batch_report import SHEET, hairstyle_sheet, lock_sheet, write_report
from fit.errors import HairfitError
from fit.io.atomic import atomic_write_json

FRAME_SUFFIXES = (".png", ".jpg", ".jpeg", ".webp")
CUT_FILE, STATUS, KEYFRAMES, FRAMES = "cut.json", "status.json", "keyframes.json", "frames.json"
CUT_SPEC = (
    'none (the whole hairstyle), {"face": [x, y]} (the whole hairstyle, a click on the face), '
    'or one lock: {"seed": [x, y]} or {"seeds": [[x, y], ...]} (one per frame), optionally '
    '"children": N or "auto"'
)
"""What a cut's optional `cut.json` holds."""
JAX_SETTINGS = (
    "jax_compilation_cache_dir",
    "jax_compilation_cache_max_size",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_cpu_enable_async_dispatch",
)
"""The parent's JAX settings every worker takes on (the command line's compile cache and
inline dispatch, `fit.compile_cache.keep_compiles`), so workers share one persistent cache."""


@dataclass(frozen=True)
class CutResult:
    """One cut's row of the report.

    Attributes:
        name: the cut's folder name.
        frames: its frames (images in the folder).
        iou_worst, iou_median: over all its frames' fit IoU (None when nothing was fitted).
        seconds: wall time of this run's work on the cut (a skipped cut: of the run that
            finished it).
        status: `ok`, `failed` or `skipped` (finished by an earlier run).
        reason: why it failed or was skipped ('' when ok, but for a sheet that could not
            be drawn).
        fitted: frames fitted by this run (a resumed cut: only those after its last
            finished frame).
        peak_rss_mb: peak resident memory of the process that fitted it, so far.
    """

    name: str
    frames: int
    iou_worst: float | None
    iou_median: float | None
    seconds: float
    status: str
    reason: str = ""
    fitted: int = 0
    peak_rss_mb: float | None = None

    def as_dict(self) -> dict:
        row = asdict(self)
        for key in ("iou_worst", "iou_median"):
            row[key] = None if row[key] is None else round(row[key], 5)
        row["seconds"] = round(self.seconds, 2)
        return row


def cut_frames(cut_dir: str | os.PathLike) -> list[Path]:
    """A cut's frames: its images (`FRAME_SUFFIXES`, any case), in name order."""
    return sorted(
        p
        for p in Path(cut_dir).iterdir()
        if p.is_file() and p.suffix.lower() in FRAME_SUFFIXES and not p.name.startswith(".")
    )


def cut_fingerprint(cut_dir: str | os.PathLike) -> str:
    """What a cut's fit depends on (its frames' names and sizes, its `cut.json`): a finished
    cut is skipped, and a stopped one resumed, only while this is unchanged."""
    digest = hashlib.sha256()
    for p in cut_frames(cut_dir):
        digest.update(f"{p.name}\0{p.stat().st_size}\0".encode())
    spec = Path(cut_dir) / CUT_FILE
    digest.update(spec.read_bytes() if spec.is_file() else b"-")
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class CutSpec:
    """What `cut.json` says of a cut: one lock (`seeds`, one per frame, and `children`), or
    the whole hairstyle (`seeds` None) with an optional click on the face."""

    seeds: list[tuple[float, float]] | None = None
    children: int | str | None = None
    face: tuple[float, float] | None = None


def _is_xy(v) -> bool:
    return (
        isinstance(v, list)
        and len(v) == 2
        and all(isinstance(c, int | float) and not isinstance(c, bool) for c in v)
    )


def read_cut_spec(cut_dir: str | os.PathLike, frames: int) -> CutSpec:
    """`cut.json` (optional: none is the whole hairstyle) → `CutSpec`; a `HairfitError`
    saying what is wrong."""
    path = Path(cut_dir) / CUT_FILE
    if not path.is_file():
        return CutSpec()
    try:
        spec = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as error:
        raise HairfitError(f"{path}: not JSON ({error})") from None
    if not isinstance(spec, dict):
        raise HairfitError(f"{path}: must be an object: {CUT_SPEC}")
    unknown = sorted(set(spec) - {"seed", "seeds", "children", "face"})
    if unknown:
        raise HairfitError(f"{path}: unknown key(s) {', '.join(unknown)}; it holds {CUT_SPEC}")
    if "face" in spec:
        if set(spec) != {"face"}:
            raise HairfitError(f"{path}: face is for the whole hairstyle, seed(s) for one lock")
        if not _is_xy(spec["face"]):
            raise HairfitError(f"{path}: face is [x, y] in pixels: {CUT_SPEC}")
        return CutSpec(face=(float(spec["face"][0]), float(spec["face"][1])))
    if ("seed" in spec) == ("seeds" in spec):
        raise HairfitError(f"{path}: give one of seed or seeds: {CUT_SPEC}")
    seeds = [spec["seed"]] * frames if "seed" in spec else spec["seeds"]
    if not isinstance(seeds, list) or not all(_is_xy(s) for s in seeds):
        raise HairfitError(f"{path}: a seed is [x, y] in pixels: {CUT_SPEC}")
    if len(seeds) != frames:
        raise HairfitError(f"{path}: {len(seeds)} seed(s) for {frames} frame(s)")
    children = spec.get("children")
    if children is not None and children != "auto":
        if not isinstance(children, int) or isinstance(children, bool) or children < 1:
            raise HairfitError(f'{path}: children is a number ≥ 1 or "auto", got {children!r}')
    return CutSpec([(float(x), float(y)) for x, y in seeds], children)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def fit_cut(
    cut_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    settings=None,
    on_frame: Callable[[], None] | None = None,
) -> CutResult:
    """Fit one cut's frames as one sequence into `out_dir` (the per-cut job of `run_batch`).

    Resumes after the keyframes already in `out_dir/keyframes.json` when `status.json`
    says they come from this same cut (`cut_fingerprint`), else starts afresh. Never raises
    for a problem of the cut: it comes back as a failed row with the reason, and is
    recorded in `status.json` with it.

    Args:
        cut_dir: the cut's folder (its frames, and `cut.json` where it names a lock or the face).
        out_dir: where its files go (`OUT/<cut>`).
        settings: `SolveSettings` for every frame (None: the shipped ones).
        on_frame: called after each frame is fitted (progress).
    """
    from fit.api import fit_frames
    from fit.io.keyframes import load_keyframes, save_keyframes

    cut_dir, out_dir = Path(cut_dir), Path(out_dir)
    start = time.perf_counter()
    frames = cut_frames(cut_dir)
    fingerprint = cut_fingerprint(cut_dir)
    previous = _read_json(out_dir / STATUS) or {}
    resume = previous.get("fingerprint") == fingerprint and (out_dir / KEYFRAMES).is_file()
    atomic_write_json(out_dir / STATUS, {"status": "running", "fingerprint": fingerprint})
    rows: list[dict] = []
    fitted = 0

    def finish(status: str, reason: str = "") -> CutResult:
        ious = [r["iou"] for r in rows]
        result = CutResult(
            cut_dir.name,
            len(frames),
            float(min(ious)) if ious else None,
            float(np.median(ious)) if ious else None,
            time.perf_counter() - start,
            status,
            reason,
            fitted,
            round(_peak_rss_mb(), 1),
        )
        atomic_write_json(out_dir / STATUS, {"fingerprint": fingerprint, **result.as_dict()})
        return result

    try:
        if not frames:
            raise HairfitError(f"{cut_dir}: no frames ({', '.join(FRAME_SUFFIXES)})")
        spec = read_cut_spec(cut_dir, len(frames))
        hairstyle = spec.seeds is None
        if resume:
            done = load_keyframes(out_dir / KEYFRAMES)
            rows = list(_read_json(out_dir / FRAMES) or [])[: len(done.frames)]
            if hairstyle and len(rows) < len(done.frames):
                # Stopped between a frame's keyframes and its report: that frame again.
                save_keyframes(out_dir / KEYFRAMES, _first_frames(done, len(rows)))
        else:
            (out_dir / KEYFRAMES).unlink(missing_ok=True)

        def frame_done(report) -> None:
            nonlocal fitted
            fitted += 1
            row = report.as_dict()
            if hairstyle:  # the frame's figure: its locks' median visible IoU
                ious = [r["iou"] for r in row["locks"] if r.get("kind") == "lock"]
                row["iou"] = float(np.median(ious)) if ious else row["hair_iou"]
            rows.append(row)
            atomic_write_json(out_dir / FRAMES, rows)
            if on_frame is not None:
                on_frame()

        common = dict(settings=settings, out=out_dir / KEYFRAMES, resume=resume)
        if hairstyle:
            from fit.solving.hairstyle import fit_hairstyle

            result = fit_hairstyle([str(f) for f in frames], face=spec.face,
                                   on_progress=frame_done, **common)  # fmt: skip
        else:
            result = fit_frames([str(f) for f in frames], seed=spec.seeds,
                                children=spec.children, on_frame=frame_done, **common)  # fmt: skip
        try:
            if hairstyle:
                hairstyle_sheet(result.keyframes, frames, out_dir / SHEET)
            else:
                rows[:] = lock_sheet(result.keyframes, frames, spec.seeds, rows, out_dir / SHEET)
        except HairfitError as error:  # no GL here: the fit stands without its picture
            return finish("ok", f"no sheet: {error}")
        atomic_write_json(out_dir / FRAMES, rows)
    except (HairfitError, ValueError) as error:
        return finish("failed", str(error))
    except Exception as error:  # a bug or a broken file: reported, the other cuts go on
        return finish("failed", f"{type(error).__name__}: {error}")
    return finish("ok")


def _first_frames(kf, n: int):
    """`kf` with only the keyframes of its first `n` frames (bundles left without any go)."""
    keep = set(kf.frames[:n])
    bundles = [
        replace(b, keyframes=[k for k in b.keyframes if k.frame in keep]) for b in kf.bundles
    ]
    return replace(kf, bundles=[b for b in bundles if b.keyframes])


def finished_row(cut_dir: Path, out_dir: Path) -> CutResult | None:
    """The `skipped` row of a cut an earlier run finished (ok, same `cut_fingerprint`), else None."""
    status = _read_json(out_dir / STATUS)
    if not isinstance(status, dict) or status.get("status") != "ok":
        return None
    if status.get("fingerprint") != cut_fingerprint(cut_dir):
        return None
    row = {k: status[k] for k in CutResult.__dataclass_fields__ if k in status}
    row.update(status="skipped", reason="finished by an earlier run", fitted=0)
    return CutResult(**row)


# -- workers -----------------------------------------------------------------------------------

_SINK = None
"""Where a worker process reports each fitted frame: (cut name, 1) on a queue."""
_READY = False


def jax_setup() -> dict:
    """This process' `JAX_SETTINGS`, for the workers."""
    import jax

    return {name: jax.config.values.get(name) for name in JAX_SETTINGS}


def _setup_worker(config: dict, sink) -> None:
    """Once per worker process, before JAX starts: the parent's JAX settings, the queue."""
    global _SINK, _READY
    _SINK = sink
    if not _READY:
        import jax

        for name, value in config.items():
            if value is not None:
                jax.config.update(name, value)
        _READY = True


def _task(job, cut_dir: Path, out_dir: Path, settings) -> CutResult:
    def tick() -> None:
        if _SINK is not None:
            _SINK.put(cut_dir.name)

    return job(cut_dir, out_dir, settings, tick)


def _ray_task(job, cut_dir, out_dir, settings, config, sink) -> CutResult:
    _setup_worker(config, sink)
    return _task(job, cut_dir, out_dir, settings)


def _drain(queue, empty, tick) -> None:
    while True:
        try:
            tick(queue.get_nowait())
        except empty:
            return


def _run_local(todo, workers, job, settings, max_tasks_per_child, tick, done) -> None:
    """The cuts in a pool of `workers` spawned processes (JAX is not fork-safe); each keeps
    its compiles for all its cuts (unless recycled after `max_tasks_per_child`)."""
    import multiprocessing
    import queue as queues
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = multiprocessing.get_context("spawn")
    sink = ctx.Queue()
    pool = ProcessPoolExecutor(
        min(workers, len(todo)),
        mp_context=ctx,
        initializer=_setup_worker,
        initargs=(jax_setup(), sink),
        max_tasks_per_child=max_tasks_per_child,
    )
    try:
        futures = {pool.submit(_task, job, c, o, settings): c.name for c, o in todo}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            _drain(sink, queues.Empty, tick)
            for future in finished:
                try:
                    done(future.result())
                except Exception as error:  # the worker died (killed, out of memory)
                    done(_failed(futures[future], f"the worker process died ({error!r})"))
        _drain(sink, queues.Empty, tick)
    except BaseException:  # interrupted: stop now (a worker would take the next cut)
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()  # what it finished is on disk; its frame in progress is lost
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    sink.close()


def _run_ray(address, todo, workers, job, settings, tick, done) -> None:
    """The same per-cut tasks on a Ray cluster (`address`: `auto`, `host:port`,
    `ray://…`), or a local one of `workers` CPUs (`local`); one CPU per task. The cuts
    and `OUT` must lie at the same paths on every node (a shared filesystem)."""
    from fit.extras import require

    ray = require("ray", "ray", "hairfit batch --ray")
    started = not ray.is_initialized()
    if started:
        options = dict(log_to_driver=False, include_dashboard=False)
        try:
            if address == "local":
                ray.init(num_cpus=workers, **options)
            else:
                ray.init(address=address, **options)
        except (ConnectionError, ValueError, RuntimeError) as error:
            raise HairfitError(
                f"--ray {address}: no Ray cluster there ({error}); start one "
                "(ray start --head) or give --ray local"
            ) from None
    refs = {}
    try:
        from ray.util.queue import Empty, Queue

        sink = Queue(actor_options={"num_cpus": 0})
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        config = jax_setup()
        refs = {remote.remote(job, c, o, settings, config, sink): c.name for c, o in todo}
        pending = list(refs)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1, timeout=0.2)
            _drain(sink, Empty, tick)
            for ref in finished:
                try:
                    done(ray.get(ref))
                except Exception as error:  # the task's process died
                    done(_failed(refs[ref], f"the Ray task died ({type(error).__name__})"))
        _drain(sink, Empty, tick)
    except BaseException:  # interrupted: the cluster's tasks stop too
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _failed(name: str, reason: str) -> CutResult:
    return CutResult(name, 0, None, None, 0.0, "failed", reason)


# -- the batch -------------------------------------------------------------------------------------


def run_batch(
    cuts_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    workers: int = 2,
    ray: str | None = None,
    settings=None,
    job: Callable[..., CutResult] = fit_cut,
    max_tasks_per_child: int | None = None,
    progress: bool = False,
) -> dict:
    """Fit every cut of `cuts_dir` into `out_dir`; returns the report (`OUT/report.json`).

    Args:
        cuts_dir: a folder with one sub-folder of frames per cut.
        out_dir: `OUT`: `OUT/<cut>/…`, `report.json`, `index.html`.
        workers: worker processes (local), or the CPUs of a local Ray (`ray="local"`);
            0 fits in this process (no pool: for debugging and tests).
        ray: None (a local pool), `local` (start a Ray of `workers` CPUs), `auto` or an
            address (connect to that cluster); a Ray already initialised here is used.
        settings: `SolveSettings` for every frame of every cut (None: the shipped ones;
            tests pass tiny ones).
        job: the per-cut job, `job(cut_dir, out_dir, settings, on_frame) -> CutResult`,
            a module-level function (workers import it).
        max_tasks_per_child: recycle a local worker after this many cuts (None: never).
        progress: one tqdm bar on stderr over the cuts' frames.

    Workers are spawned, so a script calling this needs `if __name__ == "__main__":`.
    Interrupted, it stops the workers at once; what they finished is kept for the rerun.
    """
    from tqdm import tqdm

    cuts_dir, out_dir = Path(cuts_dir), Path(out_dir)
    if not cuts_dir.is_dir():
        raise HairfitError(f"{cuts_dir}: not a folder of cuts")
    if out_dir.resolve() == cuts_dir.resolve() or cuts_dir.resolve() in out_dir.resolve().parents:
        raise HairfitError(f"{out_dir}: --out must lie outside the cuts folder {cuts_dir}")
    if workers < 0:
        raise HairfitError(f"--workers must be ≥ 0, got {workers}")
    if ray is not None and workers < 1:
        raise HairfitError("--ray needs --workers ≥ 1 (a local Ray's CPUs)")
    cuts = sorted(p for p in cuts_dir.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not cuts:
        raise HairfitError(f"{cuts_dir}: no cuts (one sub-folder of frames per cut)")
    out_dir.mkdir(parents=True, exist_ok=True)
    begin = time.perf_counter()
    rows: dict[str, CutResult] = {}
    counts = {c.name: len(cut_frames(c)) for c in cuts}
    ticks = dict.fromkeys(counts, 0)
    bar = tqdm(
        total=sum(counts.values()), desc="batch", unit="frame", disable=None if progress else True
    )

    def tick(name: str) -> None:
        if ticks[name] < counts[name]:  # a late message of a cut already counted: none
            ticks[name] += 1
            bar.update(1)

    def done(row: CutResult) -> None:
        if row.frames == 0:  # a worker that died said nothing of its cut
            row = replace(row, frames=counts.get(row.name, 0))
        rows[row.name] = row
        bar.update(max(0, counts.get(row.name, 0) - ticks.get(row.name, 0)))
        ticks[row.name] = counts.get(row.name, 0)
        bar.set_postfix_str(f"cuts {len(rows)}/{len(cuts)}")
        write_report(out_dir, cuts, rows, time.perf_counter() - begin)

    todo = []
    for cut in cuts:
        row = finished_row(cut, out_dir / cut.name)
        if row is not None:
            done(row)
        else:
            todo.append((cut, out_dir / cut.name))
    try:
        if not todo:
            pass
        elif ray is not None:
            _run_ray(ray, todo, workers, job, settings, tick, done)
        elif workers == 0:
            for cut, out in todo:
                done(job(cut, out, settings, lambda name=cut.name: tick(name)))
        else:
            _run_local(todo, workers, job, settings, max_tasks_per_child, tick, done)
    finally:
        bar.close()
    return write_report(out_dir, cuts, rows, time.perf_counter() - begin)
