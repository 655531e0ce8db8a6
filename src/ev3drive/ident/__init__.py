"""ev3drive stage: ident."""
