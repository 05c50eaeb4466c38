"""DART noise estimation (paper Sec. 4.1 and appendix), policy training and replay."""
