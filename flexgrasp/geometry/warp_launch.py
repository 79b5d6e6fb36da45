"""Warp kernel launches on CPU torch tensors at a small fixed cost.

``wp.launch`` with arrays from ``wp.from_torch`` costs ~630k instructions (~0.1-0.2 ms) of
Python a launch, whatever the size: each ``from_torch`` builds a ``wp.array`` (~60k), and
``launch`` checks and packs every argument again. The search launches ~3,500 kernels an
instance (the obstacle reads, the kinematic chain each way, the connectivity search), most of
them on a few thousand points, so that cost was ~2 % of an instance's instructions. Here:

- :func:`array` describes a tensor to Warp by its array descriptor (``array_t``: pointer,
  shape, strides), which ``wp.launch`` accepts as it is, without a ``wp.array``;
- :func:`launch` records one launch per kernel and thread (``wp.launch(record_cmd=True)``) and
  replays it: the launch bounds set for the new size, the arguments packed straight into the
  kernel's argument structure (each array checked against its parameter), and the kernel's
  entry point called: ~60k instructions, and a trilinear read of 100 points 629k -> 266k in
  all. Warp's own ``invoke`` calls the same entry point, through ctypes, which releases the
  GIL, so split launches still run side by side.

Both lean on Warp's CPU calling convention rather than on a documented API, so the first use
checks them against ``wp.launch`` on a small kernel (:func:`fast_launches`) and everything
falls back to ``wp.from_torch`` and ``wp.launch`` where that check fails.
"""

from __future__ import annotations

import ctypes
import functools
import threading
from collections.abc import Sequence
from typing import Any

import torch

_local = threading.local()
_recording = threading.Lock()


@functools.cache
def _descriptor_type():
    """Warp's array descriptor (``array_t``), or None where this Warp has none by that name."""
    try:
        from warp._src.types import array_t
    except ImportError:
        try:
            from warp.types import array_t
        except ImportError:
            return None
    return array_t


@functools.cache
def _layout(wp, dtype) -> tuple[tuple[int, ...], torch.dtype, tuple[int, ...]]:
    """One Warp element in a tensor: its trailing dimensions, the torch scalar type, and the
    strides (in values) of those dimensions when the element's values are contiguous."""
    layouts = {
        wp.float32: ((), torch.float32),
        wp.int32: ((), torch.int32),
        wp.vec3: ((3,), torch.float32),
        wp.mat33: ((3, 3), torch.float32),
    }
    if dtype not in layouts:
        raise TypeError(f"no tensor layout for Warp type {dtype}")
    inner, scalar = layouts[dtype]
    strides, step = [], 1
    for size in reversed(inner):
        strides.insert(0, step)
        step *= size
    return inner, scalar, tuple(strides)


def array(wp, t: torch.Tensor, dtype=None):
    """The CPU tensor ``t`` as a Warp array argument of element type ``dtype`` (default: its
    own scalar type, float32 or int32): ``(N, 3)`` float32 with ``wp.vec3`` is a 1D array of N
    vectors, ``(B, n, 3, 3)`` with ``wp.mat33`` a 2D array. The result keeps ``t`` alive; Warp
    reads and writes ``t``'s memory. Its trailing dimensions must hold one element each,
    contiguously."""
    if dtype is None:
        dtype = wp.int32 if t.dtype == torch.int32 else wp.float32
    inner, scalar, strides = _layout(wp, dtype)
    if t.dtype != scalar or t.device.type != "cpu":
        raise TypeError(f"a Warp {dtype.__name__} array needs a CPU {scalar} tensor, got {t.dtype}")
    k = len(inner)
    if k and (t.dim() <= k or t.shape[-k:] != inner or t.stride()[-k:] != strides):
        raise ValueError(
            f"a tensor of shape {tuple(t.shape)}, strides {t.stride()} is no array of "
            f"{dtype.__name__} (its last dimensions must be {inner}, contiguous)"
        )
    if not fast_launches(wp):
        return wp.from_torch(t, dtype=dtype, requires_grad=False)
    return _describe(t, k, dtype)


def _describe(t: torch.Tensor, k: int, dtype):
    """The descriptor of ``t`` whose last ``k`` dimensions make one Warp ``dtype``."""
    desc = _descriptor_type()()
    desc.data = t.data_ptr()
    item = t.element_size()
    ndim = t.dim() - k
    desc.ndim = ndim
    for i in range(ndim):
        desc.shape[i] = t.shape[i]
        desc.strides[i] = t.stride(i) * item
    desc.tensor = t  # Warp holds only the pointer
    desc.dtype = dtype  # for the replay's check against the kernel's parameter
    return desc


class _Replay:
    """One kernel's recorded launch on one thread, replayed with new arguments."""

    def __init__(self, wp, kernel, dim: int, args: Sequence[Any]):
        # One recording at a time: two threads recording side by side each loaded the
        # kernel's module, and a recording keeps the module loaded after its own load, which
        # may be the other thread's; the entry point in its own was then unloaded under it
        # (a crash). The entry point is taken from the module the recording keeps.
        with _recording:
            command = wp.launch(kernel, dim=dim, inputs=list(args), device="cpu", record_cmd=True)
        fields = [
            (arg.label, type(param))
            for arg, param in zip(kernel.adj.args, command.params[1:], strict=True)
        ]
        self.arguments = type("Arguments", (ctypes.Structure,), {"_fields_": fields})
        # a descriptor carries no element type and Warp checks none: a wrong array would be
        # read out of bounds, so each call's arrays are checked against the parameters
        self.arrays = [
            (i, arg.label, arg.type.dtype, arg.type.ndim)
            for i, arg in enumerate(kernel.adj.args)
            if isinstance(command.params[1 + i], _descriptor_type())
        ]
        self.key = kernel.key
        self.entry = command.module_exec.get_kernel_hooks(kernel).forward
        # only the bounds and the loaded module are kept: not the first call's tensors
        command.params, command.fwd_args = command.params[:1], None
        self.command = command

    def __call__(self, dim: int, args: Sequence[Any]) -> None:
        for i, label, dtype, ndim in self.arrays:
            a = args[i]
            if getattr(a, "ndim", None) != ndim or getattr(a, "dtype", None) is not dtype:
                raise TypeError(
                    f"kernel {self.key}: '{label}' needs a {ndim}D array of {dtype.__name__}"
                )
        self.command.set_dim(dim)
        packed = self.arguments(*args)
        self.entry(ctypes.byref(self.command.bounds), ctypes.byref(packed))


def launch(wp, kernel, dim: int, args: Sequence[Any]) -> None:
    """``kernel`` over ``dim`` threads on the CPU with ``args`` (its parameters in order:
    arrays from :func:`array`, numbers, Warp values); returns when it has run."""
    if dim <= 0:
        return
    if not fast_launches(wp):
        wp.launch(kernel, dim=dim, inputs=list(args), device="cpu")
        return
    _replay(wp, kernel, dim, args)


def _replay(wp, kernel, dim: int, args: Sequence[Any]) -> None:
    replays = getattr(_local, "replays", None)
    if replays is None:
        replays = _local.replays = {}
    replay = replays.get(kernel)
    if replay is None:
        replay = replays[kernel] = _Replay(wp, kernel, dim, args)
    replay(dim, args)


@functools.cache
def _check_kernel(wp):
    @wp.kernel
    def check_launch(
        a: wp.array(dtype=wp.vec3),
        m: wp.array2d(dtype=wp.mat33),
        k: wp.array(dtype=wp.int32),
        scale: float,
        shift: wp.vec3,
        offset: int,
        out: wp.array(dtype=wp.vec3),
    ):
        i = wp.tid() + offset
        out[i] = m[i, 1] @ (a[i] * scale) + shift * float(k[i])

    return check_launch


@functools.cache
def fast_launches(wp) -> bool:
    """Whether :func:`array` and :func:`launch` take the fast path with the initialized Warp
    module ``wp``: decided once, by running a small kernel both ways (arrays of vectors, 2D
    arrays of matrices, integers, a scalar, a vector, an offset) and comparing the results
    bit for bit."""
    if _descriptor_type() is None:
        return False
    try:
        kernel = _check_kernel(wp)
        gen = torch.Generator().manual_seed(0)
        a = torch.randn(7, 3, generator=gen)
        m = torch.randn(7, 2, 3, 3, generator=gen)
        k = torch.arange(7, dtype=torch.int32)
        slow, fast = torch.zeros(7, 3), torch.zeros(7, 3)
        wp.launch(
            kernel,
            dim=7,
            inputs=[
                wp.from_torch(a, dtype=wp.vec3),
                wp.from_torch(m, dtype=wp.mat33),
                wp.from_torch(k),
                0.5,
                wp.vec3(1.0, 2.0, 3.0),
                0,
                wp.from_torch(slow, dtype=wp.vec3),
            ],
            device="cpu",
        )
        for dim, offset in ((3, 2), (2, 5), (1, 0), (1, 1)):  # a recording, then replays
            args = [
                _describe(a, 1, wp.vec3),
                _describe(m, 2, wp.mat33),
                _describe(k, 0, wp.int32),
                0.5,
                wp.vec3(1.0, 2.0, 3.0),
                offset,
                _describe(fast, 1, wp.vec3),
            ]
            _replay(wp, kernel, dim, args)
        return bool(torch.equal(slow, fast))
    except Exception:  # noqa: BLE001 - any failure: the documented path
        return False


__all__ = ["array", "fast_launches", "launch"]
