"""The harness: datasets, shapes and caches, metrics, the runner, the result store and the CLI."""
