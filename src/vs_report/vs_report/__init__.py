"""The reproduction report: claims, tables and figures as a pure function of a sweep results directory."""
