# The same steps as .ci/run: CPU torch first, the package with dev+train extras, ruff, mypy, pytest.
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
          cache-dependency-path: pyproject.toml

      - name: Install torch 2.13.0 (CPU wheel) first
        run: |
          python -m pip install --upgrade pip
          python -m pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
          python -c "import torch; assert torch.version.cuda is None, torch.__version__; print(torch.__version__)"

      - name: Install scenegrasp[dev,train]
        run: |
          echo "torch==2.13.0" > "$RUNNER_TEMP/constraints.txt"
          python -m pip install -c "$RUNNER_TEMP/constraints.txt" -e ".[dev,train]"

      - name: ruff check
        run: ruff check .

      - name: ruff format --check
        run: ruff format --check .

      - name: mypy
        run: mypy

      - name: Tests (python -m pytest)
        run: |
          set +e
          python -m pytest
          status=$?
          if [ "$status" -eq 5 ]; then
            echo "::error::pytest collected no tests (exit code 5)"
            exit 1
          fi
          exit "$status"
