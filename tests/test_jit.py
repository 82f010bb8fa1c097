"""jaxsens's entry points compile with `jaxsens.compiler_options()` when called at the top
level, without them inside a transformation (where JAX refuses them), and without them where
XLA lacks the option or JAX does not say whether it is tracing."""

import pydoc

import jax
import jax.numpy as jnp
import pytest
from systems import pendulum_problem

import jaxsens as js
from jaxsens import _jit
from jaxsens.experiments import paper

FAST = {"xla_cpu_use_fusion_emitters": False}


def _options_of(lowered):
    """The compiler options a lowered entry point will compile with (JAX keeps them on its
    private lowering object)."""
    return dict(lowered.lowered._lowering._compiler_options_kvs)


@pytest.mark.parametrize(
    "entry_point", [js.pronto, js.rollout, js.tvlqr, js._sweep._sharded_map, paper._solve, paper._tvlqr]
)
def test_every_entry_point_is_compiled_by_jaxsens_jit(entry_point):
    assert isinstance(entry_point.lower.__self__, _jit._Jit)
    # a plain function to `help`, which shows its signature (a `_Jit` object showed none)
    name = entry_point.__name__
    assert f"{name}(" in pydoc.render_doc(entry_point, renderer=pydoc.plaintext)


def test_top_level_calls_compile_with_the_options_and_nested_ones_without():
    assert js.compiler_options() == FAST  # this XLA has the option
    problem = pendulum_problem(N=21)
    guess = jnp.zeros((21, 1))
    lowered = js.pronto.lower(problem, guess, max_steps=3, throw=False)
    assert _options_of(lowered) == FAST
    assert _options_of(js.rollout.lower(problem.dynamics, problem.simulate(guess), None, problem.params)) == FAST
    top = lowered.compile()(problem, guess, max_steps=3, throw=False)
    # inside a user's jit and under an eager grad (JAX raises on compiler options in both)
    nested = jax.jit(lambda g: js.pronto(problem, g, max_steps=3, throw=False))(guess)
    assert jnp.allclose(nested.cost, top.cost, rtol=1e-12)
    grad = jax.grad(lambda g: js.pronto(problem, g, max_steps=3, throw=False).cost)(guess)
    assert jnp.all(jnp.isfinite(grad))


@pytest.mark.parametrize("without", ["option", "trace state"])
def test_no_options_without_the_option_or_the_trace_state(monkeypatch, without):
    if without == "option":
        monkeypatch.setattr(_jit, "_FAST_COMPILE", {"xla_no_such_option_in_any_version": False})
        _jit._accepted.cache_clear()
    else:
        monkeypatch.setattr(_jit, "_trace_state_clean", lambda: False)
    try:
        add_one = _jit.jit(lambda x: x + 1)
        lowered = add_one.lower(jnp.ones(3))
        assert _options_of(lowered) == {}
        assert jnp.all(lowered.compile()(jnp.ones(3)) == 2)
        if without == "option":
            assert js.compiler_options() == {}
    finally:
        monkeypatch.undo()
        _jit._accepted.cache_clear()
    assert js.compiler_options() == FAST


@pytest.mark.parametrize("guess_kind", ["controls", "trajectory"])
def test_a_solve_holds_no_host_callback_so_the_persistent_cache_keeps_it(guess_kind):
    """JAX's persistent cache skips programs with host callbacks (as `eqx.error_if`'s): a
    solve with `throw=False` must have none, whatever its guess (a callback for a traced
    guess's grid check kept the reproduction's sensitivity solve out of the cache)."""
    problem = pendulum_problem(N=21)
    guess = jnp.zeros((21, 1)) if guess_kind == "controls" else problem.simulate(jnp.zeros((21, 1)))
    assert "callback" not in js.pronto.lower(problem, guess, max_steps=3, throw=False).as_text()
    assert "callback" in js.pronto.lower(problem, guess, max_steps=3, throw=True).as_text()  # the check sees them
