"""Stage 7, analyses over whole specs (room for `ukgen check` and `ukgen sweep`)."""
