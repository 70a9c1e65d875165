"""camnet runtime: what every process and every scenario shares, and no
scenario of its own: the shared config schema, the Zenoh keys and sessions,
process plumbing, the scenario interface and the world and robot sides, the
run folder, the recorder base and the Rerun layout."""
