"""Engine: scenarios (the paper's set-ups as validated pytrees), the control step written once,
its two backends (``arrays``, the reference; ``fast``, the unrolled kernels), and the
``lax.scan`` rollouts of :mod:`~jaxbiman.engine.simulate`."""
