"""PPO training on the minik tasks (stable-baselines3, torch; the ``rl`` extra).

Not implemented yet: it comes with the RL issue. The package exists so that the layout of the design card
(``minik_env/``, ``controllers/``, ``training/``, ``evaluation/``) is in place.
"""
