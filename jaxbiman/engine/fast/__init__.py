"""The fast engine's backend: every small vector and matrix as Python tuples of scalars.

Why: under ``jax.vmap`` the batch becomes the major axis of every array, and the physics'
inner axes are 3 and 6 long, so the array formulation (``jaxbiman.arms.robot``, ``control``,
``adaptation``...) runs as many small strided contractions that do not vectorise. Written with
each small vector unrolled into scalar ``jnp`` values, every operation of a batched step is
elementwise on a ``(B,)`` array, which XLA fuses into long vectorised loops; unbatched, the same
code compiles to few scalar kernels.

Neither the models nor the control step are written again here: the step is
:mod:`jaxbiman.engine.step`'s, and the laws, torques, object, disturbances, physics coupling,
failure checks and metrics are their modules' code (written in :mod:`jaxbiman.core.algebra`), run on
:class:`~jaxbiman.core.algebra.Vec`. What the kernels own is layout and scheduling, plus the arm's
O(n) recursions, an independent second algorithm beside ``jaxbiman.arms.robot`` (a cross-check).
``tests/test_kernels.py`` checks the arm kernels equal (<= 1e-12 relative), whole rollouts
equal (<= 1e-10) and every scenario leaf moving both engines alike.

* :mod:`.tuples` -- 3-vectors, rotations and small SPD solves on tuples of scalars;
* :mod:`.arm` -- one serial arm: DH chain, Jacobians, CRBA mass matrix, gravity, the RNEA
  velocity product, friction (O(n) recursions as in Pinocchio);
* :mod:`.backend` -- the step's backend in this layout (:class:`.backend.Tuples`);
* :mod:`.xla` -- the only place that knows XLA:CPU internals (fusion cuts).
"""

from . import arm, backend, tuples, xla

__all__ = ["arm", "backend", "tuples", "xla"]
