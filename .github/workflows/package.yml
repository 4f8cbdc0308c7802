# The harness as a user installs it: build the wheel, install it (not editable, with its
# real dependencies) into a fresh venv, fly the acceptance profile from an empty directory.
name: package

on:
  push:
  pull_request:

jobs:
  wheel:
    runs-on: ubuntu-latest
    timeout-minutes: 20
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: build the wheel
        run: python -m pip wheel --no-deps -w dist .
      - name: install into a fresh venv
        run: |
          python -m venv /tmp/venv
          /tmp/venv/bin/pip install dist/*.whl
      - name: fly from an empty directory
        run: |
          cd "$(mktemp -d)"
          /tmp/venv/bin/harness list profiles
          /tmp/venv/bin/harness fly acceptance --truth-only --quiet
          test -f runs/acceptance-c172x/truth.parquet
          ! find /tmp/venv -path '*site-packages/harness*' -name '*.nbi' | grep .
