"""The world around the swarm: wind, sensors, network, events, the safety monitor, the landing
figures, randomness."""
