"""numpy functions and their sparse Jacobians as CasADi callbacks, for IPOPT through `casadi.nlpsol`.

The whole-path problem evaluates its objective, constraints and their derivatives in numpy
(`pathnlp`, `pathrows`); these wrap them so CasADi differentiates nothing itself, and let an
interrupting signal stop IPOPT at its next iteration (`host.interrupts_polled`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, ParamSpec, TypeVar

import numpy as np

from gcss_cli import host

if TYPE_CHECKING:  # imported where used: importing casadi costs more than a task that never solves
    import casadi as ca

P = ParamSpec("P")
R = TypeVar("R")

# a numpy function of the variables x (nx,): values, or the Jacobian's dense matrix or sparse entries
NumpyFn = Callable[[np.ndarray], np.ndarray]


def stop_on_interrupt(nx: int, n_g: int, stalled: Callable[[np.ndarray], bool] | None = None) -> ca.Callback:
    """IPOPT's intermediate callback (CasADi's `iteration_callback`): stop the solve once an
    interrupting signal was received (`host.received`), or once `stalled` says so.

    Args:
        nx: the number of variables.
        n_g: the number of constraint rows.
        stalled: stalled(g) of the constraint rows' values (n_g,) at each iterate: True stops the
            solve (None: never).

    Returns:
        The callback, to pass as the `iteration_callback` option.
    """
    import casadi as ca

    class Stop(ca.Callback):
        def __init__(self) -> None:
            ca.Callback.__init__(self)
            self.construct("gcss_stop", {})

        def get_n_in(self) -> int:
            return int(ca.nlpsol_n_out())

        def get_n_out(self) -> int:
            return 1

        def get_name_in(self, i: int) -> str:
            return str(ca.nlpsol_out(i))

        def get_name_out(self, i: int) -> str:
            return "stop"

        def get_sparsity_in(self, i: int) -> ca.Sparsity:
            size = {"x": nx, "lam_x": nx, "g": n_g, "lam_g": n_g, "f": 1}.get(ca.nlpsol_out(i), 0)
            return ca.Sparsity.dense(size, 1) if size else ca.Sparsity(0, 0)

        def eval(self, arg: Sequence[ca.DM]) -> list[ca.DM]:
            stop = host.received() is not None
            if not stop and stalled is not None:
                stop = stalled(np.array(arg[g_in]).ravel())
            return [ca.DM(1.0 if stop else 0.0)]

    g_in = [str(ca.nlpsol_out(i)) for i in range(int(ca.nlpsol_n_out()))].index("g")

    return Stop()


def _kept(f: Callable[P, R], raised: list[BaseException]) -> Callable[P, R]:
    """f, with a KeyboardInterrupt (or SystemExit) it raises also appended to `raised`."""

    def call(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return f(*args, **kwargs)
        except (KeyboardInterrupt, SystemExit) as e:
            raised.append(e)
            raise

    return call


def _jacobian(name: str, nx: int, out_sparsity: ca.Sparsity, jac_sparsity: ca.Sparsity, jac_fn: NumpyFn,
              raised: list[BaseException]) -> ca.Callback:
    """The Jacobian of `numpy_function`'s function `name` as a casadi function of (x, its value)."""
    import casadi as ca

    class Jac(ca.Callback):
        def __init__(self) -> None:
            ca.Callback.__init__(self)
            self.construct(name + "_jac", {})

        def get_n_in(self) -> int:
            return 2

        def get_n_out(self) -> int:
            return 1

        def get_sparsity_in(self, i: int) -> ca.Sparsity:
            return ca.Sparsity.dense(nx, 1) if i == 0 else out_sparsity

        def get_sparsity_out(self, i: int) -> ca.Sparsity:
            return jac_sparsity

        def eval(self, arg: Sequence[ca.DM]) -> list[ca.DM]:
            return _kept(self._eval, raised)(arg)

        def _eval(self, arg: Sequence[ca.DM]) -> list[ca.DM]:
            values = np.asarray(jac_fn(np.array(arg[0]).ravel()), dtype=float)
            if values.ndim == 2:  # dense
                return [ca.DM(values)]
            return [ca.DM(jac_sparsity, values)]

    return Jac()


def numpy_function(name: str, nx: int, out_sparsity: ca.Sparsity, fn: NumpyFn, jac_sparsity: ca.Sparsity,
                   jac_fn: NumpyFn, raised: list[BaseException]) -> ca.Function:
    """A casadi function of x (nx,) evaluated by numpy, with its Jacobian also by numpy.
    A KeyboardInterrupt (or SystemExit) that an evaluation raises is appended to `raised`
    (CasADi catches it and only ends the solve with "NonIpopt_Exception_Thrown"), for the
    caller to raise again; an error ends the solve with that status, as before.

    Args:
        name: the function's name in CasADi.
        nx: the number of variables.
        out_sparsity: the value's sparsity (dense).
        fn: the value at x.
        jac_sparsity: the Jacobian's sparsity.
        jac_fn: the Jacobian at x: a dense matrix, or its nonzeros in `jac_sparsity`'s order.
        raised: where an interrupt raised in an evaluation is kept.

    Returns:
        The function (a `casadi.Callback`); it must outlive the solve that uses it.
    """
    import casadi as ca

    class Fun(ca.Callback):
        def __init__(self) -> None:
            ca.Callback.__init__(self)
            self._jacobians: list[ca.Callback] = []
            self.construct(name, {"enable_fd": False})

        def get_n_in(self) -> int:
            return 1

        def get_n_out(self) -> int:
            return 1

        def get_sparsity_in(self, i: int) -> ca.Sparsity:
            return ca.Sparsity.dense(nx, 1)

        def get_sparsity_out(self, i: int) -> ca.Sparsity:
            return out_sparsity

        def eval(self, arg: Sequence[ca.DM]) -> list[ca.DM]:
            return _kept(self._eval, raised)(arg)

        def _eval(self, arg: Sequence[ca.DM]) -> list[ca.DM]:
            return [ca.DM(np.asarray(fn(np.array(arg[0]).ravel()), dtype=float).reshape(out_sparsity.shape))]

        def has_jacobian(self) -> bool:
            return True

        def has_jac_sparsity(self, oind: int, iind: int) -> bool:
            return True

        def get_jac_sparsity(self, oind: int, iind: int, symmetric: bool) -> ca.Sparsity:
            return jac_sparsity  # else casadi takes the Jacobian as dense

        def get_jacobian(self, jname: str, inames: Sequence[str], onames: Sequence[str],
                         opts: Mapping[str, Any]) -> ca.Callback:
            jac = _jacobian(name, nx, out_sparsity, jac_sparsity, jac_fn, raised)
            self._jacobians.append(jac)  # casadi holds no Python reference: keep each alive with the function
            return jac

    return Fun()
