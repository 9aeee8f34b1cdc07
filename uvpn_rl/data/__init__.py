"""Learning from datasets: goal-reaching datasets as TorchRL replay buffers (:class:`GoalDataset`) and point-maze
datasets written by OGBench's recipe (:func:`write_pointmaze`)."""

from .goal_dataset import GoalDataset, check_dataset, load_goal_dataset, to_table_actions
from .pointmaze import DatasetRecipe, generate_pointmaze, recipe_for, write_pointmaze

__all__ = ["GoalDataset", "load_goal_dataset", "check_dataset", "to_table_actions", "DatasetRecipe", "recipe_for",
           "generate_pointmaze", "write_pointmaze"]
