# The same script as CI here: .ci/run (fresh venv, CPU torch first, the package at the lock's
# versions, ruff, mypy, pytest). Merges are gated on it.
name: CI

on:
  push:
    branches: [main]
  pull_request:

concurrency:
  group: ci-${{ github.ref }}
  cancel-in-progress: true

jobs:
  test:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: requirements/lock.txt

      - name: .ci/run (locked install, lint, types, tests)
        env:
          TORCH_INDEX_URL: https://download.pytorch.org/whl/cpu
        run: bash .ci/run
