"""ev3drive stage: apps."""
