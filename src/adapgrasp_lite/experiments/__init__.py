"""The papers' experiments: AdapGrasp Tables I-V and Figs. 5-6, the safety Tables I-II, the arm demo."""
