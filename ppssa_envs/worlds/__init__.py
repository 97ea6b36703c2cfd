"""Tasks built on outside environments through :class:`~ppssa_envs.core.behavior_task.BehaviorTask`."""
