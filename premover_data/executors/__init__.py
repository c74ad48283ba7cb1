"""Where per-item work runs: local processes by default, Ray when asked. Executors only schedule."""
