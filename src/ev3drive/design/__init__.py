"""ev3drive stage: design."""
