"""Evaluation: pose, shape and grasp metrics of SceneGrasp predictions."""
