"""From many trials to the report: the statistics (`stats`), the paper's claims and their
verdicts (`claims`, `johansson_claims`), the analysis of a store's trials (`analyze`), the
figures' shared parts (`figures`), Johansson's section (`johansson`) and the report's document
with its Markdown and HTML writers (`document`)."""
