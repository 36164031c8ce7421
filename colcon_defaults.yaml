# colcon defaults for this workspace (read when COLCON_DEFAULTS_FILE points here; env.sh
# and the Makefile set it). The root directory is itself a package (rps_calib), so colcon
# does not crawl below it: both base paths are named here.
#   COLCON_DEFAULTS_FILE=$PWD/colcon_defaults.yaml colcon build
# is the same as
#   colcon build --symlink-install --base-paths . msg_defs
build:
  base-paths: [".", "msg_defs"]
  symlink-install: true
test:
  base-paths: [".", "msg_defs"]
list:
  base-paths: [".", "msg_defs"]
graph:
  base-paths: [".", "msg_defs"]
info:
  base-paths: [".", "msg_defs"]
