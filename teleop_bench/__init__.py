"""teleop-bench: the latency benchmark, hop by hop, on one machine, across two hosts, or attached."""
