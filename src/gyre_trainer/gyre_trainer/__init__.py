"""gyre_trainer: TD3 training, evaluation, recordings, datasets and the gyre command."""
