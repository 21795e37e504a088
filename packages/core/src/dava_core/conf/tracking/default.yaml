# MLflow. uri null: $MLFLOW_TRACKING_URI, else sqlite:///<repo>/mlruns/mlflow.db.
uri: null
experiment: dava-${preset}
check_timeout_s: 3.0   # a server URL is probed this long before any work
skip_finished: true    # a (model, seed, config) cell with a FINISHED run is not retrained
resume: true           # a RUNNING/KILLED run of the cell is continued from its checkpoint
lever: null           # the lever a run measures (tag dava.lever): dava-report --levers tables them
