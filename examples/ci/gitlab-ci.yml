# GitLab CI job: co-simulation tests of the piezo loops.  Copy into .gitlab-ci.yml of the
# repository that holds your spec and tests (the paths below are this project's examples/ci/:
# copy them too, or point the paths at yours).  GitLab shows both JUnit reports in the merge
# request's test tab, and the plot of every failed assertion as the test case's attachment:
# both reports name it in the [[ATTACHMENT|reports/plots/...png]] form GitLab reads, and the
# plots are kept as artifacts.
#
# pza-cosim is not on a package index: it is installed from its git repository, the pip
# requirement PZA_COSIM below (set it to the URL and tag of the pza-cosim repository you use;
# a wheel works the same: PZA_COSIM: ./vendor/pza_cosim-0.1.0-py3-none-any.whl).
variables:
  PZA_COSIM: "pza-cosim @ git+https://gitlab.com/YOUR-GROUP/pza-cosim.git@v0.1.0"

cosim-checks:
  image: python:3.11
  script:
    - python -m pip install "$PZA_COSIM" pytest
    - pza-cosim build --out fmus && pza-cosim validate --dir fmus
    - status=0
    - pza-cosim check examples/ci/paper_claims.toml --fmu-dir fmus --junit reports/check.xml --plots reports/plots || status=1
    - pytest examples/ci --pza-fmu-dir fmus --junitxml reports/pytest.xml --pza-plots reports/plots -o junit_logging=system-out || status=1
    - exit $status
  artifacts:
    when: always
    paths:
      - reports/
    reports:
      junit: reports/*.xml
