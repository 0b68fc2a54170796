# The habits, one word each (run from the checkout, in an activated venv):
#   make install   editable install with the test and lint tools
#   make build     rebuild the Cython extensions in place (after editing csrc/ or hdpg/*.pyx)
#   make lint      ruff on the tree, mypy on the public API (what .ci/run checks)
#   make test      the test suite
#   make csrc      the C library and its C tests alone (csrc/Makefile: make -C csrc test)
#   make ci        the CI script: a fresh venv, install, lint, tests
# csrc/Makefile builds the C library for a host or a board; this file only calls it.
PYTHON ?= python

.PHONY: install build lint test csrc ci clean

install:
	$(PYTHON) -m pip install -e ".[test,lint]"

build:
	$(PYTHON) setup.py build_ext --inplace

lint:
	ruff check .
	mypy

test:
	pytest -q

csrc:
	$(MAKE) -C csrc test

ci:
	.ci/run

clean:
	$(MAKE) -C csrc clean
	rm -rf build
