# GitLab CI job: co-simulation tests of the piezo loops.  Copy into .gitlab-ci.yml of the
# repository that holds your spec and tests (here: this project's own examples/ci/); GitLab
# shows both JUnit reports in the merge request's test tab.
cosim-checks:
  image: python:3.11
  script:
    # `pip install pza-cosim` from an index, or the checkout of pza-cosim itself as here
    - python -m pip install . pytest
    - pza-cosim build --out fmus && pza-cosim validate --dir fmus
    - status=0
    - pza-cosim check examples/ci/paper_claims.toml --fmu-dir fmus --junit reports/check.xml --plots reports/plots || status=1
    - pytest examples/ci --pza-fmu-dir fmus --junitxml reports/pytest.xml || status=1
    - exit $status
  artifacts:
    when: always
    paths:
      - reports/
    reports:
      junit: reports/*.xml
