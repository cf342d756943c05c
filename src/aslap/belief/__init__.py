"""The team's belief: Ẑ (one GP posterior per observable field), h_s and φ̂ = g(Ẑ)."""

from aslap.belief.fields import DEFAULT_RULE, FieldPosterior, FormRule, field_posterior
from aslap.belief.team import Team, TeamBelief

__all__ = ["DEFAULT_RULE", "FieldPosterior", "FormRule", "Team", "TeamBelief", "field_posterior"]
