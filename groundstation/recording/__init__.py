"""MCAP recording, reading and plots of recordings."""
