"""deploy: launching the hosts (demo, tests, benchmarks) and the files for running them on real machines."""
