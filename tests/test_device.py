from __future__ import annotations

from importlib import resources

import pytest

from topoest_cl import device as D


def _info(kind, plat, name, idx, cu=2, clock=1000, ver="OpenCL 3.0"):
    return D.DeviceInfo(platform=plat, platform_version=ver, name=name, kind=kind, compute_units=cu, clock_mhz=clock, index=idx)


def test_kernels_are_installed_package_data():
    files = {p.name for p in resources.files("topoest_cl.kernels").iterdir()}
    assert {"assign.cl"} <= files
    assert "assign_nearest" in D.kernel_source("assign")


def test_at_least_one_device_and_default_is_listed():
    infos = D.list_devices()
    assert infos, "tests need an OpenCL device (pocl-opencl-icd)"
    text = D.describe_devices()
    assert text.count("*") >= 1 and "default: *" in text


def test_rank_prefers_gpu_then_fastest_cpu():
    slow_cpu = _info("cpu", "Portable Computing Language", "cpu-pypi", (0, 0))
    fast_cpu = _info("cpu", "Portable Computing Language", "cpu-debian", (1, 0))
    gpu = _info("gpu", "NVIDIA CUDA", "H100", (2, 0), cu=132)
    speed = {(0, 0): 3e9, (1, 0): 15e9}
    assert D.rank_default([slow_cpu, fast_cpu], speed)[0] is fast_cpu
    assert D.rank_default([slow_cpu, fast_cpu, gpu], speed)[0] is gpu
    # an unmeasured CPU platform never beats a measured one
    assert D.rank_default([_info("cpu", "x", "unmeasured", (3, 0)), fast_cpu], speed)[0] is fast_cpu


def test_default_measures_cpu_platforms_when_several(monkeypatch):
    a = _info("cpu", "PoCL wheel", "cpu", (0, 0))
    b = _info("cpu", "PoCL system", "cpu", (1, 0))
    monkeypatch.setattr(D, "list_devices", lambda: [a, b])
    monkeypatch.setattr(D, "_measure_cpu_speed", lambda infos: {(0, 0): 3e9, (1, 0): 14e9})
    monkeypatch.delenv(D.ENV_VAR, raising=False)
    assert D.choose_device_info(None) is b


def test_explicit_spec_and_environment(monkeypatch):
    a = _info("cpu", "Portable Computing Language", "pthread-cpu", (0, 0))
    g = _info("gpu", "NVIDIA CUDA", "NVIDIA H100", (1, 0))
    monkeypatch.setattr(D, "list_devices", lambda: [a, g])
    monkeypatch.delenv(D.ENV_VAR, raising=False)
    assert D.choose_device_info(None) is g
    assert D.choose_device_info("portable") is a
    monkeypatch.setenv(D.ENV_VAR, "pthread")
    assert D.choose_device_info(None) is a
    assert D.choose_device_info("h100") is g  # the argument wins over the environment
    with pytest.raises(ValueError, match="no OpenCL device matches 'quantum'.*available"):
        D.choose_device_info("quantum")


def test_no_platform_is_a_clear_runtime_error(monkeypatch):
    monkeypatch.setattr(D, "list_devices", lambda: [])
    with pytest.raises(RuntimeError, match="no OpenCL platform.*apt-get install pocl-opencl-icd"):
        D.choose_device_info(None)
    assert "no OpenCL platform" in D.describe_devices()


def test_programs_and_kernels_are_built_once(cl_device):
    k1 = cl_device.kernel("assign", "assign_nearest", ("-DLANES=16",))
    built = cl_device.build_seconds
    k2 = cl_device.kernel("assign", "assign_nearest", ("-DLANES=16",))
    assert k1 is k2 and cl_device.build_seconds == built
    assert D.get_device(cl_device) is cl_device
    assert D.get_device(cl_device.info.name[:6]) is D.get_device(cl_device.info.name[:6])


def test_builds_keep_their_logs_to_themselves(cl_device):
    """A successful build prints nothing (PoCL without AVX-512 logs an ABI
    warning for float16 lanes on every build); its log, if any, is kept."""
    import warnings

    fresh = D.Device(cl_device.info)  # nothing built or cached yet
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh.kernel("assign", "assign_nearest", ("-DLANES=16",))
        fresh.kernel("springs", "spring_step")
    assert fresh.build_seconds > 0
    assert set(fresh.build_logs) <= {"assign", "springs"}
    assert all(isinstance(v, str) and v for v in fresh.build_logs.values())


def test_bad_device_argument_type():
    with pytest.raises(TypeError, match="device must be"):
        D.get_device(3)


def test_bound_kernels_keep_their_own_arguments(cl_device):
    """Device.bound: an instance per argument set, built once, launched
    without setting them again; the same result as Device.run."""
    import numpy as np

    from topoest_cl.surface import graph_edges_reference

    rng = np.random.default_rng(0)
    n, k = 300, 8
    p = rng.normal(size=(n, 4)).astype(np.float32)
    nrm = np.zeros((n, 4), np.float32)
    nrm[:, 2] = 1.0
    nb = rng.integers(0, n, (n, k)).astype(np.int32)
    dist = np.linalg.norm(p[nb, :3] - p[:, None, :3], axis=2).astype(np.float32)
    sp = np.full(n, 0.6, np.float32)
    ls = cl_device.local_size("graph_edges")
    items = -(-n // ls) * ls
    outs = [cl_device.empty(n * k) for _ in range(2)]
    args = [cl_device.to_device(a) for a in (p, nrm, nb, dist, sp)]
    # two instances with different cuts and outputs
    ka = cl_device.bound("graph_edges", "graph_edges", *args, np.int32(n), np.int32(k), np.float32(0.5), np.float32(3.0), np.float32(0.35), outs[0])
    kb = cl_device.bound("graph_edges", "graph_edges", *args, np.int32(n), np.int32(k), np.float32(0.05), np.float32(1.2), np.float32(0.35), outs[1])
    assert ka is not kb
    for _ in range(2):
        cl_device.launch(kb, "graph_edges", items)
        cl_device.launch(ka, "graph_edges", items)
    got = [cl_device.read(o, np.empty((n, k), np.uint8)).astype(bool) for o in outs]
    for g, (cut, length) in zip(got, ((0.5, 3.0), (0.05, 1.2))):
        ref = graph_edges_reference(p[:, :3].astype(np.float64), nrm[:, :3].astype(np.float64), nb, dist.astype(np.float64), sp.astype(np.float64), cut, length)
        assert (g != ref).mean() < 1e-3
    assert (got[0] != got[1]).any()
    # the program is built once: more instances cost no build
    built = cl_device.build_seconds
    cl_device.bound("graph_edges", "graph_edges", *args, np.int32(n), np.int32(k), np.float32(0.5), np.float32(3.0), np.float32(0.35), outs[0])
    assert cl_device.build_seconds == built
    with pytest.raises(ValueError, match="multiple of the local size"):
        cl_device.launch(ka, "graph_edges", items + 1)


def test_the_default_device_is_chosen_once_per_environment(cl_device, monkeypatch):
    """get_device(None) asks OpenCL for the platforms once; another
    TOPOEST_DEVICE value is a choice of its own."""
    monkeypatch.delenv(D.ENV_VAR, raising=False)
    first = D.get_device(None)
    calls = []
    monkeypatch.setattr(D, "list_devices", lambda: calls.append(1) or [])
    assert D.get_device(None) is first and not calls
    monkeypatch.setenv(D.ENV_VAR, "no-such-device-anywhere")
    with pytest.raises(RuntimeError, match="no OpenCL platform"):
        D.get_device(None)
    assert calls
