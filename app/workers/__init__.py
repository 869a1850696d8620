"""Background work: the huey queue, the job runner (the Job row is the source of truth), the stages."""
