# Weekly, and by hand (Actions -> drift -> Run workflow): the same checks as CI, but with the
# newest releases of every dependency instead of requirements/lock.txt. It reports upstream
# drift early (the versions that moved are printed); it does not gate merges. When it fails,
# fix the code or add an upper bound in pyproject.toml, then refresh the lock (README).
name: drift

on:
  schedule:
    - cron: "17 5 * * 1"  # Mondays 05:17 UTC
  workflow_dispatch:

jobs:
  unlocked:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"

      - name: .ci/run with the newest releases
        env:
          TORCH_INDEX_URL: https://download.pytorch.org/whl/cpu
          SCENEGRASP_UNLOCKED: "1"
        run: bash .ci/run
