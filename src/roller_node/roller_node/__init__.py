"""Per-roller-module node: PID on tube position, consensus ADMM with neighbours, teleop, safety."""
