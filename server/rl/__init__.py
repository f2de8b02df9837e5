"""The learning: reward (Algorithm 1), methods, Double-DQN learner, replay, aggregation, trunk."""
