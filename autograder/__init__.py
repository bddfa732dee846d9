"""autograder: grade learners' chapter notebooks against intersection cases and reference images.

    python -m autograder grade PATH... [--chapter NN] [--out DIR] [--jobs N] [--timeout S]
                                       [--regrade] [--hidden-seed N | --config FILE] [--no-images]
    python -m autograder cases build      # public cases -> assets/cases/NN_name.json
    python -m autograder references       # image-check references -> assets/reference/grade_*.png

Modules: ``config`` (exercises, points, limits: the one place to tune), ``truth`` (mpmath
ground truth), ``cases`` (case generators, public and hidden), ``public`` (the public case files, all the
self-checks read), ``compare`` (one comparison for self-checks and grading), ``selfcheck``
(notebook self-checks), ``errors`` (one-line errors), ``extract`` (exercise cells),
``sandbox`` (the operating-system boundary), ``worker`` (runs learner code inside it), ``wire`` (messages
between the two), ``session`` (the grader side of a worker), ``grade`` (orchestration and outputs).
"""
