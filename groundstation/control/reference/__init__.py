"""Numpy reference control laws (report Appendix C and eq. 14) that only tests and
comparisons use; the loop runs control/kernel.py."""
