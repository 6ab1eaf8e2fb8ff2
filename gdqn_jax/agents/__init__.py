"""Agent building blocks: networks, replay buffer, exploration, schedules, losses and trainers."""
