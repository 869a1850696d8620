"""Proposals of other sightings: where else in the procedure the lesion of a track appears, found
from the track's own look and Layer 1's map, for a physician to accept (a new prompt) or dismiss."""

from app.pipeline.proposals.search import (
    Hit,
    Proposal,
    ProposalParams,
    Scanner,
    SearchTrack,
    candidate_frames,
    search_track,
)

__all__ = ["Hit", "Proposal", "ProposalParams", "Scanner", "SearchTrack", "candidate_frames", "search_track"]
