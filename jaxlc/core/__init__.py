"""The compiled core: what runs inside ``jax.jit``. ``train_d3qn`` holds one D3QN member's
training step and the sweep of members vmapped; ``train_bc`` behaviour cloning's seeds.
They take static sizes (``Program``, the agent's config) and traced hyperparameters, never
the run's config, a path or a file; ``jaxlc.harness`` builds those and runs them."""
