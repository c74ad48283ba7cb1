"""Readers of demonstration files and task definitions, one module per data source."""
