"""The learning algorithm: batched TD3 (td3) and its replay memory (replay)."""
