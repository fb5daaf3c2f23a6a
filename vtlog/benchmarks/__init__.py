"""Side-by-side benchmarks behind `vtlog bench ...`: vtlog against a baseline, same run, same data."""
