"""Shared foundations: errors, config schema validation, arena geometry. Imports nothing else of the project."""
