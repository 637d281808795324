"""The OpenCL device layer: the only module that imports pyopencl.

It owns platform/device choice, contexts, queues, program builds (each
``kernels/*.cl`` file is built once per device and build options, and its
kernels are retrieved once) and buffers.  Other modules hold a
:class:`Device` and call :meth:`Device.run` with NumPy arrays or the opaque
buffers it hands out.

Device choice is deliberate: an explicit ``device=`` string or the
``TOPOEST_DEVICE`` environment variable (a case-insensitive substring of
"platform / device"), otherwise the best GPU, otherwise the fastest CPU
platform.  When several CPU platforms are installed (Debian's PoCL next to
PyPI's ``pocl-binary-distribution``, say) they are timed on the assignment
kernel once per process and the fastest wins.
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from dataclasses import dataclass
from importlib import resources
from typing import Any, Sequence

import numpy as np

try:  # pragma: no cover - exercised only where pyopencl is missing
    import pyopencl as cl
except ImportError as exc:  # pragma: no cover
    cl = None
    _IMPORT_ERROR: Exception | None = exc
else:
    _IMPORT_ERROR = None

ENV_VAR = "TOPOEST_DEVICE"

INSTALL_HINT = (
    "install an OpenCL implementation, e.g. on Debian/Ubuntu: "
    "'apt-get install pocl-opencl-icd ocl-icd-libopencl1' (CPU), or your GPU vendor's OpenCL driver"
)

# Fixed local sizes (work-items per group) per kernel and device type; the
# values for CPU were measured on PoCL (see bench/bench_assign.py).
LOCAL_SIZE = {
    ("assign_nearest", "cpu"): 4,
    ("assign_nearest", "gpu"): 64,
    ("assign_pruned", "cpu"): 4,
    ("assign_pruned", "gpu"): 64,
    ("assign_candidates", "cpu"): 64,
    ("assign_candidates", "gpu"): 64,
    ("spring_step", "cpu"): 64,
    ("spring_step", "gpu"): 64,
    ("project_nodes", "cpu"): 64,
    ("project_nodes", "gpu"): 64,
    ("project_mesh_nodes", "cpu"): 64,
    ("project_mesh_nodes", "gpu"): 64,
    ("graph_edges", "cpu"): 64,
    ("graph_edges", "gpu"): 64,
    ("edge_list", "cpu"): 64,
    ("edge_list", "gpu"): 64,
    # one patch a work-group on a CPU: the first splits have one or two
    ("patch_covariance", "cpu"): 1,
    ("patch_covariance", "gpu"): 64,
    ("two_means", "cpu"): 1,
    ("two_means", "gpu"): 64,
    ("fit_quadrics", "cpu"): 16,
    ("fit_quadrics", "gpu"): 64,
    ("fold_check", "cpu"): 64,
    ("fold_check", "gpu"): 64,
    ("revert_nodes", "cpu"): 64,
    ("revert_nodes", "gpu"): 64,
    # one work-group does all the rounds (kernels/folds.cl)
    ("undo_rounds", "cpu"): 64,
    ("undo_rounds", "gpu"): 256,
    ("rest_lengths", "cpu"): 64,
    ("rest_lengths", "gpu"): 64,
    ("face_sides", "cpu"): 64,
    ("face_sides", "gpu"): 64,
    ("sheet_variation", "cpu"): 64,
    ("sheet_variation", "gpu"): 64,
    ("nearest_sample", "cpu"): 64,
    ("nearest_sample", "gpu"): 64,
    ("sliver_scores", "cpu"): 32,
    ("sliver_scores", "gpu"): 64,
}

#: Points handled by one work-item of the assignment kernel (float16 lanes).
ASSIGN_LANES = 16


class NoOpenCLError(RuntimeError):
    """No usable OpenCL platform or device is installed."""


@dataclass(frozen=True)
class DeviceInfo:
    """A description of one OpenCL device, independent of pyopencl."""

    platform: str
    platform_version: str
    name: str
    kind: str  # "gpu", "cpu" or "other"
    compute_units: int
    clock_mhz: int
    index: tuple[int, int]  # (platform index, device index)

    @property
    def label(self) -> str:
        return f"{self.platform} / {self.name}"


def _require_cl() -> None:
    if cl is None:
        raise NoOpenCLError(f"pyopencl cannot be imported ({_IMPORT_ERROR}); pip install pyopencl")


def list_devices() -> list[DeviceInfo]:
    """All OpenCL devices on all platforms; ``[]`` when there is none."""
    _require_cl()
    try:
        platforms = cl.get_platforms()
    except cl.Error:
        return []
    out = []
    for pi, plat in enumerate(platforms):
        try:
            devs = plat.get_devices()
        except cl.Error:
            continue
        for di, d in enumerate(devs):
            if d.type & cl.device_type.GPU:
                kind = "gpu"
            elif d.type & cl.device_type.CPU:
                kind = "cpu"
            else:
                kind = "other"
            out.append(
                DeviceInfo(
                    platform=plat.name.strip(),
                    platform_version=plat.version.strip(),
                    name=d.name.strip(),
                    kind=kind,
                    compute_units=int(d.max_compute_units),
                    clock_mhz=int(d.max_clock_frequency),
                    index=(pi, di),
                )
            )
    return out


def match_devices(infos: Sequence[DeviceInfo], spec: str) -> list[DeviceInfo]:
    """Devices whose "platform / device" label contains ``spec`` (case-insensitive)."""
    s = spec.strip().lower()
    return [d for d in infos if s in d.label.lower() or s in d.platform_version.lower()]


def rank_default(infos: Sequence[DeviceInfo], cpu_speed: dict[tuple[int, int], float]) -> list[DeviceInfo]:
    """Order devices for the default choice: GPUs first (most compute units x
    clock), then CPUs by measured assignment throughput ``cpu_speed`` (pairs/s;
    unmeasured ones last), then anything else."""

    def key(d: DeviceInfo) -> tuple:
        if d.kind == "gpu":
            return (0, -d.compute_units * max(d.clock_mhz, 1), d.index)
        if d.kind == "cpu":
            return (1, -cpu_speed.get(d.index, 0.0), d.index)
        return (2, 0, d.index)

    return sorted(infos, key=key)


_CPU_SPEED: dict[tuple[int, int], float] = {}
_DEVICES: dict[tuple[int, int], "Device"] = {}
_LOCK = threading.RLock()


def _measure_cpu_speed(infos: Sequence[DeviceInfo]) -> dict[tuple[int, int], float]:
    """Assignment-kernel pairs/s on each CPU device (measured once per process)."""
    from .partition import assign_nearest  # local import: partition uses this module

    rng = np.random.default_rng(0)
    pts = rng.standard_normal((32768, 3))
    cents = rng.standard_normal((256, 3))
    for d in infos:
        if d.kind != "cpu" or d.index in _CPU_SPEED:
            continue
        try:
            dev = _device_for(d)
            assign_nearest(pts, cents, device=dev)  # build + warm
            t0 = time.perf_counter()
            for _ in range(3):
                assign_nearest(pts, cents, device=dev)
            dt = (time.perf_counter() - t0) / 3
            _CPU_SPEED[d.index] = pts.shape[0] * cents.shape[0] / dt
        except Exception:  # a broken platform must not stop the choice
            _CPU_SPEED[d.index] = 0.0
    return dict(_CPU_SPEED)


def choose_device_info(spec: str | None = None) -> DeviceInfo:
    """The device that :func:`get_device` would use for ``spec``."""
    infos = list_devices()
    if not infos:
        raise NoOpenCLError(f"no OpenCL platform/device found; {INSTALL_HINT}")
    spec = spec if spec is not None else os.environ.get(ENV_VAR) or None
    if spec:
        hits = match_devices(infos, spec)
        if not hits:
            names = "; ".join(d.label for d in infos)
            raise ValueError(f"no OpenCL device matches {spec!r} (from device= or {ENV_VAR}); available: {names}")
        return rank_default(hits, _CPU_SPEED)[0]
    gpus = [d for d in infos if d.kind == "gpu"]
    if gpus:
        return rank_default(gpus, {})[0]
    cpus = [d for d in infos if d.kind == "cpu"]
    if len(cpus) > 1:
        speed = _measure_cpu_speed(cpus)
        return rank_default(cpus, speed)[0]
    return (cpus or infos)[0]


class Device:
    """One OpenCL device with its context, in-order queue and program cache."""

    def __init__(self, info: DeviceInfo):
        _require_cl()
        self.info = info
        plat = cl.get_platforms()[info.index[0]]
        self._cl_device = plat.get_devices()[info.index[1]]
        self.context = cl.Context([self._cl_device])
        self.queue = cl.CommandQueue(self.context)
        self._programs: dict[tuple[str, tuple[str, ...]], Any] = {}
        self._kernels: dict[tuple[str, tuple[str, ...], str], Any] = {}
        # kernel instances handed back by :meth:`release`, for :meth:`bound`
        self._free: dict[tuple[str, tuple[str, ...], str], list] = {}
        self._lock = threading.RLock()
        self.build_seconds = 0.0
        #: non-empty build logs of successful builds, by kernel file
        self.build_logs: dict[str, str] = {}

    def __repr__(self) -> str:
        return f"Device({self.info.label!r})"

    @property
    def has_fp64(self) -> bool:
        """Whether the device computes in float64 (``cl_khr_fp64``)."""
        return "cl_khr_fp64" in self._cl_device.extensions

    @property
    def kind(self) -> str:
        return "gpu" if self.info.kind == "gpu" else "cpu"

    # -- programs --------------------------------------------------------
    def kernel(self, source: str, name: str, options: Sequence[str] = ()) -> Any:
        """Kernel ``name`` from ``kernels/<source>.cl``, built once and cached."""
        opts = tuple(options)
        key = (source, opts, name)
        with self._lock:
            k = self._kernels.get(key)
            if k is not None:
                return k
            prog = self._programs.get((source, opts))
            if prog is None:
                text = kernel_source(source)
                t0 = time.perf_counter()
                try:
                    # a successful build's log goes to build_logs, not to the
                    # user: PoCL on a CPU without AVX-512 warns there about
                    # the float16 lanes' calling convention, on every build
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", cl.CompilerWarning)
                        prog = cl.Program(self.context, text).build(options=list(opts))
                    log = prog.get_build_info(self._cl_device, cl.program_build_info.LOG).strip()
                    if log:
                        self.build_logs[source] = log
                except cl.Error as exc:
                    raise RuntimeError(f"building kernels/{source}.cl on {self.info.label} failed: {exc}") from exc
                self.build_seconds += time.perf_counter() - t0
                self._programs[(source, opts)] = prog
            k = getattr(prog, name)
            self._kernels[key] = k
            return k

    def bound(self, source: str, name: str, *args: Any, options: Sequence[str] = ()) -> Any:
        """A kernel instance of its own with ``args`` set once, for
        :meth:`launch` in a loop: setting a dozen arguments per launch cost
        66-84 us here, an enqueue with them set 3 us.  An instance handed
        back by :meth:`release` is used again: making one costs 0.37 ms here
        (pyopencl looks its argument setter up in its disk cache), 4 ms an
        adaptation of the bunny at K = 1,500."""
        self.kernel(source, name, options)  # built and cached
        key = (source, tuple(options), name)
        with self._lock:
            free = self._free.get(key)
            k = free.pop() if free else None
        if k is None:
            k = cl.Kernel(self._programs[(source, tuple(options))], name)
        if len(args) != k.num_args:
            raise TypeError(f"{name} takes {k.num_args} arguments, got {len(args)}")
        for i, a in enumerate(args):
            k.set_arg(i, a)
        return k

    def release(self, source: str, name: str, kernel: Any, options: Sequence[str] = ()) -> None:
        """Hand a :meth:`bound` instance back once its launches are queued
        (the arguments of a queued launch are its own)."""
        with self._lock:
            self._free.setdefault((source, tuple(options), name), []).append(kernel)

    def launch(self, kernel: Any, name: str, work_items: int) -> None:
        """Launch a :meth:`bound` kernel over ``work_items`` (a multiple of its local size)."""
        ls = self.local_size(name)
        if work_items % ls:
            raise ValueError(f"{name}: {work_items} work-items is not a multiple of the local size {ls}")
        cl.enqueue_nd_range_kernel(self.queue, kernel, (work_items,), (ls,))

    def local_size(self, name: str) -> int:
        return LOCAL_SIZE[(name, self.kind)]

    # -- buffers -----------------------------------------------------------
    def to_device(self, array: np.ndarray) -> Any:
        """A read-only device copy of a contiguous array."""
        a = np.ascontiguousarray(array)
        mf = cl.mem_flags
        return cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)

    def empty(self, nbytes: int) -> Any:
        return cl.Buffer(self.context, cl.mem_flags.READ_WRITE, size=max(int(nbytes), 4))

    def write(self, buf: Any, array: np.ndarray, wait: bool = True) -> None:
        """Copy ``array`` into ``buf``; ``wait=False`` returns at once (31 us
        a copy here otherwise): the caller keeps ``array`` (contiguous, not
        a temporary) alive until a later read or finish has waited for it."""
        if wait:
            cl.enqueue_copy(self.queue, buf, np.ascontiguousarray(array))
        else:
            if not array.flags.c_contiguous:
                raise ValueError("an unwaited write needs a contiguous array, kept alive by the caller")
            cl.enqueue_copy(self.queue, buf, array, is_blocking=False)

    def read(self, buf: Any, out: np.ndarray) -> np.ndarray:
        cl.enqueue_copy(self.queue, out, buf)
        return out

    # -- launching -------------------------------------------------------
    def run(self, kernel: Any, name: str, work_items: int, *args: Any) -> None:
        """Launch ``kernel`` over ``work_items`` (a multiple of its local size)."""
        ls = self.local_size(name)
        if work_items % ls:
            raise ValueError(f"{name}: {work_items} work-items is not a multiple of the local size {ls}")
        kernel(self.queue, (work_items,), (ls,), *args)

    def finish(self) -> None:
        self.queue.finish()


def kernel_source(name: str) -> str:
    """Text of ``kernels/<name>.cl`` as installed with the package."""
    try:
        return resources.files("topoest_cl.kernels").joinpath(f"{name}.cl").read_text()
    except (FileNotFoundError, ModuleNotFoundError) as exc:
        raise RuntimeError(f"kernel source kernels/{name}.cl is missing from the installed package") from exc


def _device_for(info: DeviceInfo) -> Device:
    with _LOCK:
        dev = _DEVICES.get(info.index)
        if dev is None:
            dev = Device(info)
            _DEVICES[info.index] = dev
        return dev


def get_device(device: "Device | str | None" = None) -> Device:
    """The :class:`Device` for ``device`` (a Device, a name substring or None)."""
    if isinstance(device, Device):
        return device
    if device is not None and not isinstance(device, str):
        raise TypeError(f"device must be a topoest_cl Device, a name substring or None, not {type(device).__name__}")
    # the choice, once made, stands for the process (the platforms do not
    # change): asking OpenCL for them cost 40 us a call, and the stages ask
    # a few hundred times a run
    key = (device, os.environ.get(ENV_VAR))
    dev = _CHOSEN.get(key)
    if dev is None:
        dev = _CHOSEN[key] = _device_for(choose_device_info(device))
    return dev


#: :func:`get_device`'s choice per (spec, environment variable)
_CHOSEN: dict[tuple[str | None, str | None], Device] = {}


def all_devices() -> list[Device]:
    """Every available device, for tests that compare kernels on each."""
    return [_device_for(d) for d in list_devices()]


def describe_devices() -> str:
    """A listing of platforms and devices, the default marked with ``*``."""
    infos = list_devices()
    if not infos:
        return f"no OpenCL platform/device found; {INSTALL_HINT}"
    try:
        chosen = choose_device_info(None).index
    except ValueError as exc:
        chosen = None
        note = str(exc)
    else:
        note = ""
    lines = []
    for d in infos:
        mark = "*" if d.index == chosen else " "
        speed = _CPU_SPEED.get(d.index)
        extra = f", measured {speed / 1e9:.1f} G pairs/s" if speed else ""
        lines.append(
            f"{mark} [{d.index[0]}:{d.index[1]}] {d.label} ({d.kind}, {d.compute_units} units, "
            f"{d.clock_mhz} MHz; {d.platform_version}{extra})"
        )
    env = os.environ.get(ENV_VAR)
    lines.append(f"default: {'*' if chosen is not None else 'none'}" + (f" ({ENV_VAR}={env!r})" if env else ""))
    if note:
        lines.append(note)
    return "\n".join(lines)
