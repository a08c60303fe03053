"""The report document (``testbed report DIR``): its blocks and renderings, and the
sections that ``report`` assembles from the statistics and the figures."""
