# GitHub Actions workflow: co-simulation tests of the piezo loops on every push.
# Copy to .github/workflows/cosim.yml of the repository that holds your spec and tests
# (here: this project's own examples/ci/).  Both jobs' JUnit XML is shown on the run's page.
name: cosim-checks

on:
  push:
  pull_request:

jobs:
  cosim:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install pza-cosim and pytest
        # `pip install pza-cosim` from an index, or the checkout of pza-cosim itself as here
        run: python -m pip install . pytest
      - name: Build the FMUs
        run: pza-cosim build --out fmus && pza-cosim validate --dir fmus
      - name: pza-cosim check (the spec)
        run: >-
          pza-cosim check examples/ci/paper_claims.toml --fmu-dir fmus
          --junit reports/check.xml --plots reports/plots
      - name: pytest with the pza-cosim plugin
        if: always()
        run: pytest examples/ci --pza-fmu-dir fmus --junitxml reports/pytest.xml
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
