# MLflow. The environment variable MLFLOW_TRACKING_URI, when set, wins over uri.
uri: sqlite:///${results_root}/mlflow.db
experiment: shoepose
