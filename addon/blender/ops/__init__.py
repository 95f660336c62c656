"""Every operator (`courtside.*`); failures reach the user through `reporting.reports_errors`."""
