"""deploy: what ships to the machines (Zenoh configs, service units, certificates, router, link check)."""
