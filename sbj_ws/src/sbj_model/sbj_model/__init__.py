"""The SBJ model: dynamics, juggling constraints and the nominal optimal control problem."""
