"""The manager: command grammar, state machine (data in ``fsm/``) and the dialogue that drives the modules."""
