# Default parameters of rerun_viewer (live Rerun view):
# the values the node declares.
# Installed as share/truss_bringup/config/rerun_viewer.yaml; start the node with
#   rerun_viewer --ros-args --params-file <this file> [-p name:=value ...]
# (later files and -p win). Ranges and descriptions: the node module's PARAMS.
/**:
  ros__parameters:
    robot: octahedron
    sink: spawn
    url: rerun+http://127.0.0.1:9876/proxy
    admm: false
    margins: true
