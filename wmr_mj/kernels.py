"""numba's side of the compiled loop: it compiles the loop body (wmr_mj/body.py) together with
the components' kernels (docs/api.md, "Fast controllers: the kernel contract"), compiles the
laser's scan kernels (wmr_mj/laser_kernel.py), and binds the mj_* calls of the MuJoCo plant's
and laser's kernels to MuJoCo's C entry points.

Nothing here is a copy of a component's code: the body and every kernel are plain Python, run
as they are by the Python loop and compiled as they are here. Compiled code calls the same
functions with the same arguments in the same order, numba compiles without fast-math (no
fused multiply-add, no reordering) and calls the same libm: both give the same bits
(tests/test_compiled_loop.py).

Importing this module imports numba and compiles nothing; `compile_body` compiles, or loads
numba's cache (wmr_mj/kernel_cache.py).
"""

from __future__ import annotations

import types
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import llvmlite.binding as llvm
import mujoco
import numba
from llvmlite import ir
from numba import literal_unroll
from numba.core.registry import CPUDispatcher
from numba.extending import intrinsic, overload, register_jitable

from wmr_mj.body import write_row
from wmr_mj.jitable import marked
from wmr_mj.kernel_cache import SOURCES, kernel_cache_dir
from wmr_mj.schema import ROW


def _mujoco_library() -> Path:
    """The libmujoco the mujoco package loaded (libmujoco.so.X.Y.Z on Linux, .dylib on macOS,
    mujoco.dll on Windows)."""
    here = Path(mujoco.__file__).parent
    found = sorted(p for pat in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
                   for p in here.glob(pat))
    if not found:
        raise ImportError(f"no MuJoCo shared library beside {here}")
    return found[0]


# The JIT resolves mj_step by name in that library: the compiled call is the one the bindings
# make, with the same process-wide state (warning handler, plugins).
llvm.load_library_permanently(str(_mujoco_library()))
_intp, _void, _intc = numba.types.intp, numba.types.void, numba.types.intc
# mj_step(const mjModel* m, mjData* d), the pointers passed as integers (MjModel._address).
_mj_step = numba.types.ExternalFunction("mj_step", _void(_intp, _intp))
_mj_step1 = numba.types.ExternalFunction("mj_step1", _void(_intp, _intp))
_mj_step2 = numba.types.ExternalFunction("mj_step2", _void(_intp, _intp))
# mj_forwardSkip(m, d, int skipstage, int skipsensor)
_mj_forward_skip = numba.types.ExternalFunction("mj_forwardSkip",
                                                _void(_intp, _intp, _intc, _intc))
# The laser's scan (wmr_mj/laser_kernel.py): kinematics and position-stage sensors of its twin.
_mj_kinematics = numba.types.ExternalFunction("mj_kinematics", _void(_intp, _intp))
_mj_sensor_pos = numba.types.ExternalFunction("mj_sensorPos", _void(_intp, _intp))


# The bindings' functions, given an implementation in compiled code: there the MuJoCo plant's
# kernel passes the model's and data's addresses instead of the objects (plants/mujoco_plant.py).
def _bind(py_fn, c_fn) -> None:
    """mujoco.py_fn(m, d) in compiled code: c_fn on the addresses."""
    @overload(py_fn)
    def _ov(m, d):
        if isinstance(m, numba.types.Integer):
            return lambda m, d: c_fn(m, d)


for _py, _c in ((mujoco.mj_step, _mj_step), (mujoco.mj_step1, _mj_step1),
                (mujoco.mj_step2, _mj_step2), (mujoco.mj_kinematics, _mj_kinematics),
                (mujoco.mj_sensorPos, _mj_sensor_pos)):
    _bind(_py, _c)
del _py, _c


@overload(mujoco.mj_forwardSkip)
def _ov_mj_forward_skip(m, d, skipstage, skipsensor):
    if isinstance(m, numba.types.Integer):
        return lambda m, d, skipstage, skipsensor: _mj_forward_skip(m, d, skipstage,
                                                                     skipsensor)


@overload(write_row)
def _ov_write_row(buf, k, row):
    def impl(buf, k, row):
        j = k * ROW
        for v in literal_unroll(row):
            buf[j] = v
            j += 1
    return impl


@intrinsic
def _call_back(typingctx, address):
    """Call the C function `int64 f(void)` at `address` (an integer): a callback into Python
    (wmr_mj/callback.py), which takes the GIL the compiled body's caller holds."""
    if not isinstance(address, numba.types.Integer):
        return None

    def codegen(context, builder, signature, args):
        fn = builder.inttoptr(args[0], ir.FunctionType(ir.IntType(64), []).as_pointer())
        return builder.call(fn, [])

    return numba.types.int64(address), codegen


def call_controller(cc, cs, ob, ref, resp, x):
    """The controller kernel of a controller without one (wmr_mj/callback.py): cc[0] is the
    address of the callback that runs its step(obs, ref) and leaves its torques in cs and its
    extras in x. A controller that raised stops the body here, before the step's row and plant
    step; CallbackSteps raises its exception again."""
    if _call_back(cc[0]) != 0:
        raise RuntimeError("the controller raised")
    return cs[0], cs[1]


# Arguments unboxed once: numba's call of a compiled function converts each argument from its
# Python object (an array's costs an allocation), which for the loop body's arguments costs as
# much as the step's own arithmetic. `hold` stores their compiled form once, in a buffer of the
# caller's; a function compiled with `kept` reads them from there at each call.
@intrinsic
def _store(typingctx, address, value):
    """value's compiled form stored at `address`, with a reference (freed by _drop)."""
    def codegen(context, builder, signature, args):
        ty = signature.args[1]
        ptr = builder.inttoptr(args[0], context.get_value_type(ty).as_pointer())
        context.nrt.incref(builder, ty, args[1])
        builder.store(args[1], ptr)
        return context.get_dummy_value()

    return numba.types.none(address, value), codegen


@intrinsic
def kept(typingctx, address, proto):
    """The value of type `proto` (a type passed as an argument) stored at `address` by
    hold."""
    ty = proto.instance_type

    def codegen(context, builder, signature, args):
        ptr = builder.inttoptr(args[0], context.get_value_type(ty).as_pointer())
        value = builder.load(ptr)
        context.nrt.incref(builder, ty, value)  # the caller's own reference, which it drops
        return value

    return ty(address, proto), codegen


@intrinsic
def _drop(typingctx, address, proto):
    ty = proto.instance_type

    def codegen(context, builder, signature, args):
        ptr = builder.inttoptr(args[0], context.get_value_type(ty).as_pointer())
        context.nrt.decref(builder, ty, builder.load(ptr))
        return context.get_dummy_value()

    return numba.types.none(address, proto), codegen


@numba.njit(cache=True)
def _hold(address, value):
    _store(address, value)


@numba.njit(cache=True)
def _release(address, proto):
    _drop(address, proto)


def hold(value: tuple) -> tuple[int, Any, Any]:
    """`value` (a tuple of the loop body's arguments) unboxed once: (its address, its numba type,
    the buffer that holds it). The buffer keeps references to value's arrays until
    `release(address, type)`; the caller keeps the buffer alive until then."""
    import numpy as np
    from numba.core.registry import cpu_target

    proto = numba.typeof(value)
    ctx = cpu_target.target_context
    size = ctx.get_abi_sizeof(ctx.get_value_type(proto))
    buffer = np.zeros(size // 8 + 1)  # float64: 8-byte aligned
    address = int(buffer.ctypes.data)
    _hold(address, value)
    return address, proto, buffer


def release(address: int, proto: Any, buffer: Any) -> None:
    """The references `hold` took (`buffer` is passed only to be kept alive until now)."""
    _release(address, proto)


def one_step(k, steps, address, proto):
    """Steps 0..steps-1 of `body` (bound by compile_one_step) on the arguments held at
    `address`, with its tables offset by -k: step k of a run, its log row 0."""
    return body(0, steps, -k, *kept(address, proto))  # noqa: F821 (bound per body)


def compile_one_step(fn: Any, components: Sequence[Callable], key: tuple) -> Any:
    """one_step compiled around the compiled loop body `fn` (compile_body's, of `components`
    and `key`), cached as it is."""
    bound = types.FunctionType(one_step.__code__, {**globals(), "body": fn}, "one_step")
    bound.__module__, bound.__qualname__ = __name__, "one_step"
    return compile_body(bound, components, (*key, "one_step"))


def held_call(i, address, proto):
    """`kernel(i, *arguments)` on the arguments held at `address` (bound by compile_held)."""
    return kernel(i, *kept(address, proto))  # noqa: F821 (bound per kernel)


def compile_held(kernel: Callable, key: tuple) -> Any:
    """held_call compiled around the plain kernel `kernel` (cached as a loop body is, under
    `key`): a kernel called often, between chunks, at the cost of one integer argument."""
    bound = types.FunctionType(held_call.__code__, {**globals(), "kernel": kernel},
                               "held_call")
    bound.__module__, bound.__qualname__ = __name__, "held_call"
    return compile_body(bound, [kernel], key)


def entry_point(fn: Any, args: tuple) -> Callable:
    """The compiled function `fn`'s own entry point for these arguments' types, past the
    dispatcher's type resolution (which for a numba type passed as an argument costs far more
    than a short call); `fn` itself where it has not been compiled for them."""
    entry = fn.overloads.get(tuple(fn.typeof_pyval(a) for a in args))
    return entry.entry_point if entry is not None else fn


_REGISTERED: list[Callable] = []


def _register(fn: Callable) -> None:
    """Make a plain function callable from compiled code, once."""
    if isinstance(fn, CPUDispatcher) or any(f is fn for f in _REGISTERED):
        return
    register_jitable(fn)
    _REGISTERED.append(fn)


def _source(fn: Callable) -> Path | None:
    py = getattr(fn, "py_func", fn)
    code = getattr(py, "__code__", None)
    return Path(code.co_filename).resolve() if code is not None else None


_COMPILED: dict[tuple, Any] = {}


def compile_body(body: types.FunctionType, components: Sequence[Callable], key: tuple) -> Any:
    """The loop body `body` (wmr_mj/body.py's chunk, its globals bound to `components`)
    compiled. Cached on disk where every component comes from this project's sources
    (kernel_cache.SOURCES, which key the folder); a kernel from elsewhere (a user's) is compiled
    afresh in each process. `key` names the combination (one compiled body per combination and
    process)."""
    found = _COMPILED.get(key)
    if found is not None:
        return found
    for fn in marked():
        _register(fn)
    for fn in components:
        _register(fn)
    ours = {p.resolve() for p in SOURCES}
    cacheable = all(_source(fn) in ours for fn in components)
    if cacheable:
        saved = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = kernel_cache_dir(numba.__version__, mujoco.__version__,
                                                  *map(str, key))
        try:
            fn = numba.njit(cache=True)(body)
        finally:
            numba.config.CACHE_DIR = saved
    else:
        fn = numba.njit(body)
    _COMPILED[key] = fn
    return fn
