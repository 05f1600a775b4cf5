# maglevctl as a CI gate on GitLab CI: design -> verify (JUnit) -> codegen -> report.
#
# Copy to .gitlab-ci.yml (or include it) in the repository that holds the plant
# spec and set SPEC.  The job fails when the certificate fails (verify exits 1);
# the JUnit report (shown in the merge request's test report) and the
# certificate are kept in any case, the generated C headers (with their
# CMakeLists.txt) and report.html when the gate passed.
# tests/test_ci_templates.py runs these steps in order.
maglevctl:
  image: python:3.11
  variables:
    SPEC: plants/triple_maglev.yaml   # the plant spec, in this repository
    OUT: build/maglevctl              # every artefact of the run
    MAGLEVCTL: maglevctl              # the package to install (pin a version, or a wheel's path)
  before_script:
    - python -m pip install "$MAGLEVCTL"
  script:
    - maglevctl design-remote "$SPEC" -o "$OUT/design.h5"
    - maglevctl verify "$OUT/design.h5" --plant "$SPEC" --junit "$OUT/verify.junit.xml"
    - maglevctl codegen "$OUT/design.h5" --target c -o "$OUT/codegen"
    - maglevctl report "$OUT"
  artifacts:
    when: always
    paths:
      - $OUT/verify.junit.xml
      - $OUT/design.certificate.json
      - $OUT/codegen/
      - $OUT/report.html
    reports:
      junit: $OUT/verify.junit.xml
