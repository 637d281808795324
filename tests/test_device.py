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


def test_bad_device_argument_type():
    with pytest.raises(TypeError, match="device must be"):
        D.get_device(3)
