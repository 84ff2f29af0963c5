"""Exception type of the ehas_fuzzy_controller package."""


class FuzzyControllerError(ValueError):
    """Invalid controller setting, rule table, input or .fis file; the message names the setting, its value and what is allowed."""
