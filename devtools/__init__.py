"""The repository's own tools (not shipped in the wheel): the doc generators and the import checker."""
