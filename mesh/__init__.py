"""camnet mesh: TDMA state propagation, state table, link emulator, wire format."""
