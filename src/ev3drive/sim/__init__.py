"""ev3drive stage: sim."""
