"""Reports: the paper's tables and figures from ``make paper`` (``paper``) and shared figure helpers such as
contact sheets (``sheets``)."""
