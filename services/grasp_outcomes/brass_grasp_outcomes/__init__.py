"""brass/grasp_outcomes: robots report grasp outcomes into a shared writable dataset and
query success-rate estimates pooled from everyone's reports."""
