"""ev3drive stage: io."""
