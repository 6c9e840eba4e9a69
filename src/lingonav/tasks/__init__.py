"""Tasks: episodes, configs, samplers, batched task logic, one module per task.

:mod:`lingonav.tasks.registry` holds a :class:`~lingonav.tasks.registry.TaskSpec` per task
(PointNav, RoomNav, VLN, ObjectNav, NAV-NF, Street); everything else reads it.
"""

from lingonav.tasks.registry import TaskSpec, get_task, make_batch, register_task, task_names, tasks

__all__ = ["TaskSpec", "get_task", "make_batch", "register_task", "task_names", "tasks"]
