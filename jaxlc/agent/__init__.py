"""The D3QN agent (networks, losses and updates) and the behaviour-cloning baseline."""
