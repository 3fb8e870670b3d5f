"""Research analyses of trained runs, above training: ablations, decision-time caution,
collision diagnosis, robustness, the safety / success trade-off, and their figures."""
