"""Adapters to other RL toolkits: ``jaxlc.interop.gymnasium`` (Gymnasium single and vector
envs, the optional ``gym`` extra) and ``jaxlc.interop.gymnax`` (gymnax 0.x's
``step -> (obs, state, reward, done, info)`` for PureJaxRL-family code such as rejax; no extra)."""
