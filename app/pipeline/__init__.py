"""Pure stages: numpy and dataclasses in and out. No database, HTTP, or GPU framework at module level."""
