"""Research code the command never imports: the baselines compared with, the benchmark
protocol, training the refiner."""
