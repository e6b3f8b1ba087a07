"""Analysis: figures, the results and tuning tables of sweeps, animations, drawing the field and
the throughput benchmarks."""
