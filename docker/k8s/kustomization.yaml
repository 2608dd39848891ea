# kubectl create secret generic tether-tls --from-file=docker/tls/   (scripts/make-tls output)
# kubectl apply -k docker/k8s/
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - tether-server.yaml
  - tether-frontend.yaml
