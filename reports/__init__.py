"""Reports from stored results only: leaderboard tables, error curves."""
