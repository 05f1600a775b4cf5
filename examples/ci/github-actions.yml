# maglevctl as a CI gate on GitHub Actions: design -> verify (JUnit) -> codegen -> report.
#
# Copy to .github/workflows/maglevctl.yml in the repository that holds the plant
# spec and set SPEC.  The job fails when the certificate fails (verify exits 1);
# the JUnit report and the certificate are uploaded in any case, the generated
# C headers (with their CMakeLists.txt) and report.html when the gate passed.
# tests/test_ci_templates.py runs these steps in order.
name: maglevctl

on:
  push:
  pull_request:

jobs:
  certify:
    runs-on: ubuntu-latest
    env:
      SPEC: plants/triple_maglev.yaml   # the plant spec, in this repository
      OUT: build/maglevctl              # every artefact of the run
      MAGLEVCTL: maglevctl              # the package to install (pin a version, or a wheel's path)
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install maglevctl
        run: python -m pip install "$MAGLEVCTL"
      - name: Design
        run: maglevctl design-remote "$SPEC" -o "$OUT/design.h5"
      - name: Verify (JUnit)
        run: maglevctl verify "$OUT/design.h5" --plant "$SPEC" --junit "$OUT/verify.junit.xml"
      - name: Codegen
        run: maglevctl codegen "$OUT/design.h5" --target c -o "$OUT/codegen"
      - name: Report
        run: maglevctl report "$OUT"
      - name: Upload the JUnit report and the certificate
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: maglevctl-verify
          if-no-files-found: error
          path: |
            ${{ env.OUT }}/verify.junit.xml
            ${{ env.OUT }}/design.certificate.json
      - name: Upload the generated headers and the report
        uses: actions/upload-artifact@v4
        with:
          name: maglevctl-build
          if-no-files-found: error
          path: |
            ${{ env.OUT }}/codegen
            ${{ env.OUT }}/report.html
