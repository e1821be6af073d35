# GitHub Actions workflow: co-simulation tests of the piezo loops on every push.
# Copy to .github/workflows/cosim.yml of the repository that holds your spec and tests (the
# paths below are this project's examples/ci/: copy them too, or point the paths at yours).
#
# pza-cosim is not on a package index: it is installed from its git repository, the pip
# requirement PZA_COSIM below (set it to the URL and tag of the pza-cosim repository you use;
# a wheel works the same: PZA_COSIM: ./vendor/pza_cosim-0.1.0-py3-none-any.whl).
name: cosim-checks

on:
  push:
  pull_request:

# the JUnit report action writes a check run; the checkout only reads
permissions:
  contents: read
  checks: write

env:
  PZA_COSIM: "pza-cosim @ git+https://github.com/YOUR-ORG/pza-cosim.git@v0.1.0"

jobs:
  cosim:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install pza-cosim and pytest
        run: python -m pip install "$PZA_COSIM" pytest
      - name: Build the FMUs
        run: pza-cosim build --out fmus && pza-cosim validate --dir fmus
      - name: pza-cosim check (the spec)
        run: >-
          pza-cosim check examples/ci/paper_claims.toml --fmu-dir fmus
          --junit reports/check.xml --plots reports/plots
      - name: pytest with the pza-cosim plugin
        if: always()
        run: >-
          pytest examples/ci --pza-fmu-dir fmus --junitxml reports/pytest.xml
          --pza-plots reports/plots -o junit_logging=system-out
      - name: Keep the reports and the plots of failures
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: cosim-reports
          path: reports/
      - name: Show the JUnit results
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: reports/*.xml
