"""What the ``report`` command (``benchmarks/report.py``) draws on: the tables as frames
(:mod:`.tables`), the plots (:mod:`.plots`), number and Markdown formatting
(:mod:`.formatting`), and the grasp gallery (:mod:`.gallery`).
"""
