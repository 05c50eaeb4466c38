# colcon defaults for this workspace (setup.sh points COLCON_DEFAULTS_FILE here).
# The packages live in ../src; build/, install/ and log/ land beside this file.
build:
  base-paths: ["../src"]
  # Python edits reach the install through symlinks; setup.sh rebuilds when files are
  # added or removed or a setup.py / setup.cfg / package.xml changes.
  symlink-install: true
  event-handlers: ["console_cohesion-", "summary+"]
