"""Sweeps over large batches: a map sharded across all JAX devices, chunked on each.

    out[i] = fn(batch[i], *args)   for i = 0 .. B-1

The batch (any pytree whose leaves share a leading axis of size B) is padded to a multiple of
the number of devices, placed across a one-axis `jax.sharding.Mesh` with a `NamedSharding`,
and each device maps `fn` over its share with `jax.lax.map(..., batch_size=chunk_size)`: a
vmap over `chunk_size` elements at a time, so memory is bounded by the chunk, not by B. `args`
are replicated. The same call runs on one CPU, on several GPUs, and on several hosts after
`jax.distributed.initialize()` (the mesh then spans every process's devices; each process
passes the same batch, computes its share, and gets a global array back, or with `gather=True`
the whole output as numpy arrays).
"""

import hashlib
import math
import operator

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ._jit import jit


def sweep(fn, batch, args=(), *, chunk_size: int = 1024, mesh: Mesh | None = None, gather: bool = False):
    """Map `fn` over the leading axis of `batch`, sharded across devices and chunked.

    **Arguments:**

    - `fn`: `fn(element, *args) -> pytree of arrays`, a JAX-traceable function of one batch
      element (reduce each element to what you need: a rollout's L2 error, not its trajectory,
      keeps the output small).
    - `batch`: a pytree of arrays with a common leading axis B (e.g. `Params` with each field
      of shape (B,), or an array of friction ratios).
    - `args`: a tuple of pytrees passed to every call unchanged (the nominal trajectory, gains).
    - `chunk_size`: how many elements each device evaluates at once (vmapped).
    - `mesh`: a one-axis `Mesh` to shard over (default: all of `jax.devices()`).
    - `gather`: return the outputs as numpy arrays, whole on every process (across processes
      each holds only its share of a global array; numpy cannot read the others').

    **Returns:** the outputs, stacked on a leading axis of size B: sharded over `mesh` where
    B is a multiple of its number of devices; otherwise the padding is cut off, and the result
    is whatever sharding JAX gives that slice (on CPU, replicated). With `gather`, numpy arrays.

    **Raises** a `ValueError`, on every process, where the processes pass different batches or
    `args` (each would compute its share of another sweep).

    **Example** (the friction sweep of Figure 3 over 100,000 ratios):

        def error(r, trajectory, gains):
            p = eqx.tree_at(lambda p: p.mu, params, r * params.mu)
            return jaxsens.l2_error(jaxsens.rollout(viv.dynamics, trajectory, gains, p),
                                    trajectory, states=(0, 1))

        E = jaxsens.sweep(error, jnp.linspace(0.55, 1.75, 100_000), (sol.trajectory, K))

    With `jaxsens.scalarize(viv.dynamics, trig="polynomial")` in place of `viv.dynamics`,
    rollouts run about 5x faster (1000 of 10 s at dt = 0.01 s, closed loop, one vmapped call:
    0.28 against 1.44 s, `jaxsens.scalarize(viv.dynamics)` 0.55 s, in one process).
    """
    leaves = jax.tree.leaves(batch)
    if not leaves or any(jnp.ndim(x) == 0 for x in leaves):
        alike = (
            isinstance(batch, (list, tuple))
            and leaves
            and all(jnp.ndim(x) == 0 for x in leaves)
            and all(jax.tree.structure(b) == jax.tree.structure(batch[0]) for b in batch)
        )
        if alike and len(batch) == len(leaves):
            got = f"a {type(batch).__name__} of {len(leaves)} scalars: `jnp.asarray(batch)` makes it one array"
        elif alike:  # of pytrees, as dicts of parameters
            got = (
                f"a {type(batch).__name__} of {len(batch)} {type(batch[0]).__name__}s of scalars: "
                f"`jax.tree.map(lambda *v: jnp.stack(v), *batch)` stacks them into one, of arrays"
            )
        else:
            got = repr(batch)[:80]
        raise ValueError(f"`batch` must be a pytree of arrays with a common leading (batch) axis; got {got}.")
    B = jnp.shape(leaves[0])[0]
    if any(jnp.shape(x)[0] != B for x in leaves):
        shapes = [jnp.shape(x) for x in leaves]
        raise ValueError(f"every leaf of `batch` must have the same leading size; got shapes {shapes}.")
    if not isinstance(args, tuple):
        raise TypeError(
            f"`args` must be a tuple of the extra arguments of `fn`, got {type(args).__name__}: "
            f"pass `args=(x,)` for one."
        )
    try:
        size = operator.index(chunk_size)
    except TypeError:
        size = 0
    if size < 1:
        raise ValueError(f"`chunk_size` must be a positive integer, got {chunk_size!r}.")
    chunk_size = size
    if mesh is None:
        mesh = Mesh(np.asarray(jax.devices()), ("batch",))
    if len(mesh.axis_names) != 1:
        raise ValueError(f"`mesh` must have one axis, got axes {mesh.axis_names}.")
    if jax.process_count() > 1:
        _check_the_same_on_every_process(batch, args)
    D = mesh.devices.size
    padded = D * math.ceil(B / D)
    batch = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], padded - B, axis=0)]), batch)
    batch = jax.device_put(batch, NamedSharding(mesh, PartitionSpec(mesh.axis_names[0])))
    out = _sharded_map(fn, batch, args, mesh, min(int(chunk_size), padded // D))
    out = jax.tree.map(lambda x: x[:B], out)
    if not gather:
        return out
    if jax.process_count() == 1:
        return jax.tree.map(np.asarray, out)
    from jax.experimental import multihost_utils

    return jax.tree.map(np.asarray, multihost_utils.process_allgather(out, tiled=True))


@jit
def _sharded_map(fn, batch, args, mesh, chunk_size):
    spec = PartitionSpec(mesh.axis_names[0])

    def local(batch, args):
        return jax.lax.map(lambda x: fn(x, *args), batch, batch_size=chunk_size)

    return jax.shard_map(local, mesh=mesh, in_specs=(spec, PartitionSpec()), out_specs=spec, check_vma=False)(
        batch, args
    )


def _digest(tree) -> int:
    """A 31-bit digest of the shapes, dtypes and values of `tree`'s array leaves that this
    process holds whole (functions and static fields are not compared: their reprs name memory
    addresses)."""
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        if isinstance(leaf, (np.ndarray, np.generic, jax.Array, float, int)) and getattr(
            leaf, "is_fully_addressable", True
        ):
            a = np.asarray(leaf)
            h.update(f"{a.shape}{a.dtype}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return int.from_bytes(h.digest()[:4], "little") >> 1


def _check_the_same_on_every_process(batch, args):
    from jax.experimental import multihost_utils

    size = jnp.shape(jax.tree.leaves(batch)[0])[0]
    mine = np.array([size, _digest(batch), _digest(args)], np.int32)
    every = np.asarray(multihost_utils.process_allgather(mine))  # (processes, 3), the same shape on all
    for name, column in (("batch", 1), ("args", 2)):
        other = next((i for i in range(1, len(every)) if every[i, column] != every[0, column]), None)
        if other is None:
            continue
        if name == "batch" and every[other, 0] != every[0, 0]:
            what = f"{every[0, 0]} elements on process 0, {every[other, 0]} on process {other}"
        else:
            what = f"other values on process {other} than on process 0"
        raise ValueError(
            f"`{name}` differs between processes ({what}): every process must pass the same `batch` "
            f"and `args`, and each computes its share of that one sweep."
        )
