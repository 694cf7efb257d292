"""Compile a frame's Warp modules in parallel before the frame first runs.

Warp compiles (or loads from its kernel cache) a module the first time one of its kernels is launched, so the
first step of a fresh env compiles every module it uses one after another: MuJoCo-Warp's modules, the closure
kernels it builds per model (``cache_kernel``: modules of their own, named after the closure and a hash, that
exist only once the step's code has asked for them), Newton's and ours. :func:`preload` finds them by running
the frame once *dry* and then loads them with ``workers`` threads (``wp.force_load``, one module per call).

The dry run executes the frame's Python code, so every kernel object it launches is created exactly as in a
real run, but no work reaches the device:

* ``Module.load`` records (module, device, block dim) and refuses, and ``wp.launch`` (``launch_tiled`` goes
  through it) returns at that point: no kernel runs and nothing is compiled yet;
* copies, fills and memsets (``wp.copy``, ``array.assign`` / ``zero_`` / ``fill_``) are skipped when they
  would write memory that existed before the dry run (an array the frame allocates itself is still initialised,
  so a cached scratch array holds what it would); the ``wp.utils`` scans and sorts are skipped;
* ``wp.capture_if`` takes both branches and ``wp.capture_while`` runs its body once (their conditions are read
  on the host outside a capture and would not change);
* the host state of the objects passed as ``keep`` (their attribute dictionaries: a solver's step counter, the
  env's stream cache) is restored afterwards.

The frame's results are therefore what they would be without the warm-up, bit for bit (``tests/test_warmup.py``).
Before an env exists, :func:`prefetch` loads the named modules of :data:`BUILD_MODULES` the same way (the build
itself compiles about half of a cold start); ``make_env`` does both with ``sim.compile_workers`` threads.
Anything the dry run does not reach (a branch taken on the host from device data) is compiled when it first
runs, as before. The dry run reads Warp's private ``warp._src`` modules (``Module``, ``array._init_new``); a
Warp without them gets no warm-up (``preload`` returns ``{"skipped": ...}``) rather than an error.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

import warp as wp

__all__ = ["BUILD_MODULES", "compile_workers", "dry_run", "load_parallel", "prefetch", "preload"]

BUILD_MODULES = (
    "shapeverse_warp.kernels.body", "shapeverse_warp.kernels.retarget", "shapeverse_warp.kernels.pd",
    "shapeverse_warp.kernels.observation", "shapeverse_warp.kernels.reward", "shapeverse_warp.kernels.reset",
    "shapeverse_warp.kernels.sim_state", "shapeverse_warp.kernels.termination", "shapeverse_warp.kernels.timing",
    "shapeverse_warp.kernels.action",
    "newton._src.solvers.mujoco.kernels", "newton._src.sim.articulation", "mujoco_warp._src.forward",
    "mujoco_warp._src.smooth", "mujoco_warp._src.passive", "mujoco_warp._src.solver", "mujoco_warp._src.set_const",
    "mujoco_warp._src.derivative", "newton._src.geometry.bvh", "mujoco_warp._src.support",
    "mujoco_warp._src.constraint",
)
"""The named Warp modules (Python modules with kernels) that building an env and stepping it compile, as
``benchmarks/cold_start.py`` lists them on the CPU: ours first (imported already, they compile while Newton's
and MuJoCo-Warp's modules are imported), then the engine's, largest first. :func:`prefetch` loads them in
parallel before the env is built, since the build itself compiles about half of a cold start's milliseconds
(Newton's model and solver kernels, MuJoCo-Warp's ``smooth`` and ``set_const``, our body kernels) before any
step exists to run dry. A name no longer used costs its compile and nothing else; one missing is compiled when
first launched."""


def compile_workers(setting: int | None) -> int:
    """Threads for the warm-up from ``sim.compile_workers``: None → ``os.cpu_count()`` divided among the ranks
    of a distributed run on this host (``LOCAL_WORLD_SIZE``, set by torchrun); 0 or 1 → 1 (off).

    Raises:
        ConfigError: naming ``sim.compile_workers`` for anything but None or an int in [0, 1024].
    """
    from shapeverse_warp.validation import check_field

    check_field("sim", "compile_workers", setting)
    if setting is None:
        try:
            ranks = max(int(os.environ.get("LOCAL_WORLD_SIZE", "1")), 1)
        except ValueError:
            ranks = 1
        return max(int(os.cpu_count() or 1) // ranks, 1)
    return max(int(setting), 1)


class _Deferred(Exception):
    """Raised by the dry ``Module.load``: the launch that asked for the module stops there."""


def _private():
    """Warp's classes the dry run patches, or None where this Warp lacks them."""
    try:
        from warp._src import context, types
    except ImportError:
        return None
    if not all(hasattr(context, name) for name in ("Module", "launch", "copy", "capture_if", "capture_while")):
        return None
    if not hasattr(types.array, "_init_new"):
        return None
    return context, types


DRY_BLOCK_SIZE = 256
"""The block size a dry run's occupancy query answers (its module is recorded and loaded all the same)."""


@contextlib.contextmanager
def dry_run(record: list):
    """Within: launches record ``(module, device, block_dim)`` into ``record`` and run nothing, and writes to
    memory allocated before the block are skipped (module docstring). Not thread-safe: one dry run at a time,
    nothing else using Warp meanwhile."""
    found = _private()
    if found is None:
        raise RuntimeError("this Warp has no warp._src.context.Module / types.array._init_new: no dry run")
    context, types = found
    array = types.array
    fresh: list[tuple[int, int]] = []  # (ptr, capacity) of the memory allocated inside the block

    def is_fresh(arr) -> bool:
        ptr = getattr(arr, "ptr", None)
        if ptr is None:
            return True  # empty: nothing to protect
        return any(start <= ptr < start + size for start, size in fresh)

    # Every attribute the dry run replaces, with its original (restored afterwards); the launch-like functions
    # exist both in warp's context module and under the public ``wp`` name.
    patched = [(context.Module, "load"), *((array, n) for n in ("_init_new", "zero_", "fill_", "assign")),
               *((owner, n) for n in ("launch", "copy", "capture_if", "capture_while", "get_suggested_block_size")
                 for owner in (context, wp))]
    saved = {(owner, name): getattr(owner, name) for owner, name in patched}
    launch, copy, init_new = context.launch, context.copy, array._init_new
    suggested_block_size = context.get_suggested_block_size
    zero_, fill_, assign = array.zero_, array.fill_, array.assign
    utils = {}
    for name in ("array_scan", "radix_sort_pairs", "segmented_sort_pairs", "runlength_encode", "array_cast"):
        if hasattr(wp.utils, name):
            utils[name] = getattr(wp.utils, name)
            saved[(wp.utils, name)] = utils[name]

    def dry_load(self, device, block_dim=None, *args, **kwargs):
        record.append((self, wp.get_device(device), block_dim))
        raise _Deferred(self.name)

    def dry_launch(*args, **kwargs):
        try:
            return launch(*args, **kwargs)
        except _Deferred:
            return None

    def dry_init_new(self, *args, **kwargs):
        init_new(self, *args, **kwargs)
        if getattr(self, "ptr", None) is not None:
            fresh.append((int(self.ptr), int(self.capacity)))

    def guarded(method):
        def write(self, *args, **kwargs):
            if is_fresh(self):
                return method(self, *args, **kwargs)
            return None
        return write

    def dry_copy(dest, src, *args, **kwargs):
        if is_fresh(dest):
            return copy(dest, src, *args, **kwargs)
        return None

    def dry_capture_if(condition, on_true=None, on_false=None, stream=None, **kwargs):
        for branch in (on_true, on_false):
            if callable(branch):
                branch(**kwargs)

    def dry_capture_while(condition, while_body, stream=None, **kwargs):
        if callable(while_body):
            while_body(**kwargs)

    def dry_suggested_block_size(kernel, device=None):
        # The CUDA occupancy query loads the kernel's module (MuJoCo-Warp's broadphase asks before its
        # launch): recorded like a launch, and a default block size for the dry launch that follows.
        try:
            return suggested_block_size(kernel, device)
        except _Deferred:
            return (DRY_BLOCK_SIZE, 1)

    def skipped(*args, **kwargs):
        return None

    patches = {
        (context.Module, "load"): dry_load,
        (array, "_init_new"): dry_init_new,
        (array, "zero_"): guarded(zero_),
        (array, "fill_"): guarded(fill_),
        (array, "assign"): guarded(assign),
        (context, "launch"): dry_launch,
        (wp, "launch"): dry_launch,
        (context, "copy"): dry_copy,
        (wp, "copy"): dry_copy,
        (context, "capture_if"): dry_capture_if,
        (wp, "capture_if"): dry_capture_if,
        (context, "capture_while"): dry_capture_while,
        (wp, "capture_while"): dry_capture_while,
        (context, "get_suggested_block_size"): dry_suggested_block_size,
        (wp, "get_suggested_block_size"): dry_suggested_block_size,
    }
    patches.update({(wp.utils, name): skipped for name in utils})
    try:
        for (owner, name), value in patches.items():
            setattr(owner, name, value)
        yield record
    finally:
        for (owner, name), value in saved.items():
            setattr(owner, name, value)


def load_parallel(loads: Iterable[tuple], workers: int) -> int:
    """Load ``(module, device, block_dim)`` triples with ``workers`` threads (``wp.force_load`` of one module
    per call, so each keeps the block dim its launch asked for); the largest modules first. Returns how many
    were loaded. An error of any load is raised here, after the others finished."""
    unique = {}
    for module, device, block_dim in loads:
        unique.setdefault((id(module), str(device), block_dim), (module, device, block_dim))
    todo = sorted(unique.values(), key=lambda item: -_size(item[0]))
    if not todo:
        return 0

    def load(item):
        module, device, block_dim = item
        wp.force_load(device=device, modules=[module], block_dim=block_dim, max_workers=0)

    if workers <= 1 or len(todo) == 1:
        for item in todo:
            load(item)
    else:
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="warp-load") as pool:
            for future in [pool.submit(load, item) for item in todo]:
                future.result()
    return len(todo)


def _size(module) -> int:
    """A module's compile cost, roughly: the source lines of its kernels and functions."""
    total = 0
    for kernel in getattr(module, "kernels", {}).values():
        total += len(getattr(getattr(kernel, "adj", None), "source", "") or "")
    for function in getattr(module, "functions", {}).values():
        total += len(getattr(getattr(function, "adj", None), "source", "") or "")
    return total


def prefetch(device, workers: int, names: Iterable[str] = BUILD_MODULES) -> dict:
    """Import and load the named Warp modules (default :data:`BUILD_MODULES`) on ``device`` with ``workers``
    threads (``wp.load_module`` of one module per call), before an env is built. A name that cannot be
    imported or holds no Warp code is skipped. Returns ``{"modules": loaded, "load_s": ..., "workers": ...}``."""
    import importlib

    device = wp.get_device(device)
    start = time.perf_counter()
    found = []

    block_dim = 1 if device.is_cpu else 256  # what a launch without a block_dim asks for (wp.launch)

    def load(module):
        wp.load_module(module, device=device, block_dim=block_dim, max_workers=0)

    # Each module is submitted as soon as it is imported: its compile overlaps the next imports.
    with ThreadPoolExecutor(max_workers=max(int(workers), 1), thread_name_prefix="warp-load") as pool:
        futures = []
        for name in names:
            try:
                importlib.import_module(name)
            except ImportError:
                continue
            module = _registered(name)
            if module is not None:
                found.append(module)
                futures.append(pool.submit(load, module))
        for future in futures:
            future.result()
    return {"modules": len(found), "load_s": round(time.perf_counter() - start, 3), "workers": int(workers)}


def _registered(name: str):
    """Warp's module of that Python module, or None (no Warp code in it, or a Warp without the registry)."""
    try:
        from warp._src.context import user_modules
    except ImportError:
        return None
    return user_modules.get(name)


def preload(frame: Callable[[], None], workers: int, keep: Iterable = ()) -> dict:
    """Run ``frame`` dry (:func:`dry_run`), then load every module it launched with ``workers`` threads.

    Args:
        frame: the launches to warm up (an env's reset and step), called once with no device work done.
        workers: loader threads (1: the modules are still loaded, one after another).
        keep: objects whose attribute dictionaries are restored after the dry run (their host state).

    Returns:
        ``{"modules": loaded, "dry_s": ..., "load_s": ..., "workers": ...}`` (``{"skipped": why}`` where this
        Warp has no dry run).
    """
    if _private() is None:
        return {"skipped": "this Warp has no warp._src.context.Module"}
    keep = [obj for obj in keep if hasattr(obj, "__dict__")]
    saved = [(obj, dict(vars(obj))) for obj in keep]
    record: list = []
    start = time.perf_counter()
    try:
        with dry_run(record):
            frame()
    finally:
        for obj, attrs in saved:
            obj.__dict__.clear()
            obj.__dict__.update(attrs)
    dry_s = time.perf_counter() - start
    start = time.perf_counter()
    loaded = load_parallel(record, workers)
    return {"modules": loaded, "dry_s": round(dry_s, 3), "load_s": round(time.perf_counter() - start, 3),
            "workers": int(workers)}
