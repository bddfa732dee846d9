"""autograder: grade learners' chapter notebooks against intersection cases and reference images."""
