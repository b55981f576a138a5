"""The core's shared types and ports, imported by ``mission``, ``perception``, ``vlm``, ``sim``
and ``report`` alike (so none of them imports another for its types):

- :mod:`~culvert_vision.core.observation`: what the cameras hand over (``Camera1Frame``,
  ``Camera2Frame``).
- :mod:`~culvert_vision.core.ports`: ``Proposer`` and ``Assessor`` and what they return
  (``RoiProposal``, ``ProposalResult``, ``AssessmentResult``, ``VlmFailure``), the assessment
  labels, and the pre-flight ``CheckResult``.
- :mod:`~culvert_vision.core.defects`: the defect vocabulary, one table (``VOCABULARY``) that
  the schemas, the prompts, the condition coding and the simulator read.
- :mod:`~culvert_vision.core.kinds`: keyword kinds (``KEYWORD_KINDS``) of free text, to count
  findings by.

Plain data and protocols: ``core`` imports only ``geometry``. Nothing is imported here.
"""
