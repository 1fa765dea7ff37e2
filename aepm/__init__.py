"""Stage two: the AEPM transformer that estimates the masked right knee, its training and evaluation."""
