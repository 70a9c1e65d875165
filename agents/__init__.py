"""camnet agents: the controllers and estimators of the papers, and the agent process."""
