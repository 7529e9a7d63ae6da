SHELL := /bin/bash
PY ?= python

.PHONY: format lint type pytest test ci quickstart

format:
	ruff check --fix .
	black .

lint:
	ruff check .
	black --check .

type:
	mypy

pytest:
	$(PY) -m pytest tests -q -rs

test: lint type pytest

ci:
	bash .ci/run

# One command for a newcomer: set up a virtual environment and run the quick comparison.
quickstart:
	bash examples/quickstart.sh
