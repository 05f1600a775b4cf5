# pre-commit hooks of maglevctl.  In a repository holding plant specs and design files:
#
#   repos:
#     - repo: <this repository>
#       rev: <tag>
#       hooks:
#         - id: maglevctl-verify
#
# maglevctl-verify re-runs verify's checks on every changed design file (*.h5 with
# maglevctl's marker; other .h5 files are skipped) against the tracked plant spec
# whose sha256 the design records, writes nothing, and refuses the commit when a
# design fails its gate or its spec is not in the repository (args: [--plant, SPEC]
# names the spec instead).
- id: maglevctl-verify
  name: maglevctl verify (changed design files)
  description: Re-verify changed maglevctl design files against their plant specs; refuse a failing design.
  entry: maglevctl reverify
  language: python
  files: '\.(h5|hdf5)$'
  types: [file]
  require_serial: true
