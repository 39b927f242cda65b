"""Heat: the surfaces' radiation exchange, conduction and energy balance (issue 20)."""
