"""The controllers: sliding-mode control (8), the event-triggered ETSMC (14) with its trigger rules
(21), robust variants of the law, and the baseline controllers it is compared with.
"""
