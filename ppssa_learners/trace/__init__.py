"""This project's trace learner (``"trace"``)."""
