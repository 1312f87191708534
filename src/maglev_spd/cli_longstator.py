"""Long-stator subcommands (simulate longstator, switch, evaluate, report)."""
