"""A pybullet stand-in for the AR.Drone 2.0: arenas, world, Gymnasium env, bus bridge.

Importing the package registers `navren/Arena-v0`, so the server can reach the sim in
process through `gymnasium.make("sim_client:navren/Arena-v0", ...)` without importing it.
"""

from sim_client.gym_env import register_envs

register_envs()
