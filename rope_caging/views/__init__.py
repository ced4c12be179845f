"""Pictures of a plan: PNG rendering and the interactive HTML view."""
