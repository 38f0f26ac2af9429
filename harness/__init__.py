"""The local harness: the hosts as processes on this machine (loopback or two network namespaces) for
the demo, the tests and the benchmarks. Nothing here ships to the vehicle or ground machines (that is
deploy/), and no host imports it."""
