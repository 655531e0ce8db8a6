"""ev3drive stage: validate."""
