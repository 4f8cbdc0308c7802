# Nightly accuracy campaign: `make nightly` (trajectories/nightly.toml, ~2 min on 2 cores,
# budget 20) with the results history carried from night to night in the Actions cache.
# The job fails when a metric regresses beyond its threshold (harness nightly exits 1);
# the report (index.html, summary.md, summary.json) is uploaded either way.
# Pull requests touching the campaign code run a tiny matrix end to end instead.
name: nightly

on:
  schedule:
    - cron: "17 2 * * *"        # 02:17 UTC every night
  workflow_dispatch:
  pull_request:
    paths:
      - "harness/campaign/**"
      - "harness/campaign_cli.py"
      - "harness/history.py"
      - "harness/bench.py"
      - "analysis/nightly_report.py"
      - "trajectories/nightly.toml"
      - ".github/workflows/nightly.yml"

concurrency:
  group: nightly-${{ github.ref }}
  cancel-in-progress: false

jobs:
  tiny:
    if: github.event_name == 'pull_request'
    runs-on: ubuntu-latest
    timeout-minutes: 20
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: install
        run: make .venv/.installed
      - name: tiny campaign end to end
        run: |
          .venv/bin/harness nightly tests/campaign/tiny.toml --out reports/tiny \
              --db reports/tiny/history.sqlite --quiet
          .venv/bin/harness history position.rms_h_m --db reports/tiny/history.sqlite
          .venv/bin/harness bench --quick
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: tiny-report
          path: |
            reports/tiny/index.html
            reports/tiny/summary.*

  nightly:
    if: github.event_name != 'pull_request'
    runs-on: ubuntu-latest
    timeout-minutes: 40
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: restore the results history
        uses: actions/cache/restore@v4
        with:
          path: runs/history.sqlite
          key: nightly-history-${{ github.run_id }}
          restore-keys: nightly-history-
      - name: install
        run: make .venv/.installed
      - name: nightly campaign and report
        id: nightly
        run: |
          set +e
          make nightly
          echo "rc=$?" >> "$GITHUB_OUTPUT"
      - name: save the results history
        if: always()
        uses: actions/cache/save@v4
        with:
          path: runs/history.sqlite
          key: nightly-history-${{ github.run_id }}
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: nightly-report-${{ github.run_id }}
          path: |
            reports/*/index.html
            reports/*/summary.*
            reports/*/campaign/campaign.json
            reports/*/campaign/runs/*/run.log
      - name: trend
        if: always()
        run: .venv/bin/harness history position.rms_h_m --last 30 --name nightly || true
      - name: gate on regressions
        run: |
          rc="${{ steps.nightly.outputs.rc }}"
          if [ "$rc" != "0" ]; then
            echo "make nightly failed (exit $rc): a metric regressed beyond its threshold" \
                 "(harness nightly exits 1) or the campaign could not run; see the report"
            exit 1
          fi
