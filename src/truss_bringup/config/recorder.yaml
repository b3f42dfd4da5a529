# Default parameters of recorder (all topics to a rosbag2 MCAP bag):
# the values the node declares.
# Installed as share/truss_bringup/config/recorder.yaml; start the node with
#   recorder --ros-args --params-file <this file> [-p name:=value ...]
# (later files and -p win). Ranges and descriptions: the node module's PARAMS.
/**:
  ros__parameters:
    output: ''
    discovery_period: 0.25
    exclude: ['/parameter_events']
    depth: 1000
    drain_timeout: 10.0
    flush_period: 0.5
    chunk_size: 1048576
    executor: events
