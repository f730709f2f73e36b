"""PyBullet: the world, its renderer and the gripper's grasp trial."""
