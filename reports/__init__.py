"""Reports: pandas tables with bootstrap CIs, matplotlib figures, report documents."""
